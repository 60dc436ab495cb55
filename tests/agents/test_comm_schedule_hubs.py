"""Hubs under a graph schedule, in process: whom a hub hears and how turns group follow the graph in
force at the tick; what a hub learned under an earlier graph it keeps."""

import pytest

from agents import setup
from agents.hub import Hub
from agents.registry import load_config
from agents.schedule import TurnSchedule
from comms.local import run_episode
from world import graphs
from world.messages import Commit, Proposal, TickReport
from world.streams import counter_uniform, pack

SHORT = dict(horizon=50, arrivals_until=40)
CHANGES = [{"at": 7, "graph": "ring"}, {"at": 15, "graph": "gamma5", "add": [[1, 3]]},
           {"at": 25, "remove": [[1, 3]], "add": [[3, 1]]}, {"at": 35, "graph": "complete", "remove": [[2, 1]]}]


@pytest.mark.parametrize("policy", ["ibr", "edd", "hungarian"])
def test_changing_to_the_same_graph_changes_nothing(policy):
    fixed = load_config(policy=policy, graph="ring", **SHORT)
    same = load_config(policy=policy, graph="ring", schedule=[{"at": 10, "graph": "ring"}, {"at": 20, "add": [[1, 2]]}],
                       **SHORT)
    for trial in range(2):
        a, b = run_episode(fixed, trial), run_episode(same, trial)
        assert (a.outcomes, a.rounds, a.dispatches) == (b.outcomes, b.rounds, b.dispatches)
        assert b.gammas == [5] * 50 and len(same.comm_schedule().periods) == 3


@pytest.mark.parametrize("policy", ["ibr", "hungarian"])
def test_a_hub_hears_exactly_the_hubs_it_observes_at_each_tick(policy, monkeypatch, every_message):
    config = load_config(policy=policy, schedule=CHANGES, **SHORT)
    comm = config.comm_schedule()
    heard = []
    for name in ("on_proposal", "on_status"):
        original = getattr(Hub, name)

        def spy(self, msg, original=original, name=name):
            heard.append((self.hub, msg.hub, msg.t, name))
            return original(self, msg)
        monkeypatch.setattr(Hub, name, spy)
    plannable = set()  # (hub, t) with an idle drone and a package to send it to
    take_report = Hub.take_report

    def reported(self, report):
        plans = take_report(self, report)
        if plans:
            plannable.add((report.hub, report.t))
        return plans
    monkeypatch.setattr(Hub, "take_report", reported)
    result = run_episode(config, 0)
    assert result.gammas == comm.gammas(50) and result.gammas[7] == 5 and result.gammas[40] == 2
    assert all(sender in comm.observed(receiver, comm.period(t)) for receiver, sender, t, _ in heard)
    # a hub that cannot plan proposes nothing
    assert all((sender, t) in plannable for _, sender, t, name in heard if name == "on_proposal")
    for p in comm.periods:  # and every edge in force whose observed hub could plan carried something
        carried = {(r, s) for r, s, t, _ in heard if p.start <= t < p.end}
        planned = {(r, s) for r, s in p.graph.edges if any((s, t) in plannable for t in range(p.start, p.end))}
        assert planned <= carried <= set(p.graph.edges)
    assert not any((h, t) in plannable for h in comm.hubs for t in range(7, 15))  # ring's period: all drones away
    assert result.outcomes != run_episode(load_config(policy=policy, **SHORT), 0).outcomes


def test_turn_phases_follow_the_graph_in_force():
    config = load_config(schedule=[{"at": 5, "graph": "empty"}], **SHORT)
    turns = TurnSchedule(config.comm_schedule(), key=7)
    for t in range(10):
        phases = turns.phases(t, 1)
        assert [len(p) for p in phases] == ([1] * 5 if t < 5 else [5])
        assert sorted(h for p in phases for h in p) == [1, 2, 3, 4, 5]
        assert turns.hub_order(t, 1) == TurnSchedule(graphs.complete(5), key=7).hub_order(t, 1)  # orders: graph-free


def test_every_rounds_orders_are_the_counter_hashs_stable_orders():
    """Round 1's orders drawn in blocks of ticks, a later round's for its tick alone: both are the
    stable sort of each hub's draw counter_uniform(key, (1, r, h, t)), and of each drone's
    counter_uniform(key, (2, r, d, t)) among a hub's idle drones."""
    for hubs, key in ((5, 7), (10, 2**63 + 5)):
        turns = TurnSchedule(graphs.complete(hubs), key=key)
        for r in (1, 2, 7):
            for t in (0, 1, 199, 255, 256, 1000):
                drawn = {h: counter_uniform(key, pack(1, r, h, t)) for h in range(1, hubs + 1)}
                assert turns.hub_order(t, r) == tuple(sorted(drawn, key=drawn.__getitem__))
                for drones in ((3, 4), (0, 1, 2), (20, 37, 99, 130)):
                    drawn = {d: counter_uniform(key, pack(2, r, d, t)) for d in drones}
                    assert turns.drone_order(t, r, drones) == sorted(drones, key=drawn.__getitem__)


def _report(t, tasks=()):
    return TickReport(t=t, hub=1, new_tasks=tuple(tasks), arrivals=(), idle=(0,))


def test_what_a_hub_learned_under_an_earlier_graph_it_keeps():
    config = load_config(schedule=[{"at": 1, "graph": "empty"}], **SHORT)
    hub = setup.hub(config, 0, 1)
    task = setup.world(config, 0).tasks[0]
    hub.on_report(_report(0, [task]))
    assert hub.observed == {2, 3, 4, 5}
    hub.on_proposal(Proposal(0, 1, 2, ((3, task.id),), True))  # hub 2's drone 3 takes the package
    hub.on_proposal(Proposal(1, 1, 3, ((6, task.id),), True))  # hub 3 at tick 1: no longer observed then
    hub.on_commit(Commit(0, 1))
    # the world reports, with tick 1, what it dispatched at tick 0 from the hubs observed at tick 0
    hub.on_report(_report(1)._replace(attempted=(task.id,)))
    assert hub.observed == frozenset() and hub.ready(1, 1)
    assert 3 not in {g for g, _ in hub._peer_proposals.get(1, {})}
    hub.on_report(_report(2))
    assert task.id in hub._book.attempted  # kept under the new graph: it is never offered again
    assert task.id not in hub._book.columns(2).tasks.tolist()
