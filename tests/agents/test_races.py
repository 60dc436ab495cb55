"""The two races of lockstep, each forced into its bad order (no luck involved), and the world's own
judgement of what hubs say about themselves."""

import math

import pytest

from agents.registry import load_config as load
from comms.local import Episode, HubsInProcess, run_episode
from world.messages import Proposal

CONFIG = dict(graph="ring", horizon=60, arrivals_until=40, seed=3)


class HeldAtObserver(HubsInProcess):
    """Hub ``sender``'s final proposal of tick ``t`` reaches observer ``observer`` only after the
    observer's report of t + 1 (the world and the other observers have it at once): what Zenoh may
    do under load, since nothing orders one publisher's message to the world and to its observers."""

    def __init__(self, episode, hubs, sender, observer, held_ticks):
        super().__init__(episode.graph, hubs, episode.schedule)
        self.sender, self.observer, self.held_ticks = sender, observer, held_ticks
        self.held = []
        self.delivered_late = 0

    def proposals(self, t, r):
        heard = {}
        for phase in self._schedule.phases(t, r):
            for proposal in [self._hubs[h].take_turn(t, r) for h in phase]:
                heard[proposal.hub] = proposal
                for hub in self._observers[proposal.hub]:
                    if proposal.hub == self.sender and hub.hub == self.observer and t in self.held_ticks:
                        self.held.append(proposal)
                    else:
                        hub.on_proposal(proposal)
        return heard

    def send_reports(self, reports):
        super().send_reports(reports)
        for proposal in self.held:  # after the next tick's report: too late for the tick it was of
            assert self._hubs[self.observer].on_proposal(proposal) is not None  # refused as a past tick's
            self.delivered_late += 1
        self.held = []


@pytest.mark.parametrize("policy", ["edd", "hungarian"])
def test_an_observed_proposal_arriving_after_the_next_report_changes_no_outcome(policy, every_message):
    """Race 1: hub 1's proposals of ticks the observer does not read (hub 1 comes after hub 5 in
    the tick's order) reach hub 5 only after its next report. Hub 5 learns what was attempted from
    the world's report, so every package ends as in the undisturbed run."""
    config = load(policy=policy, **CONFIG)
    episode = Episode.build(config, 0)
    order = {t: episode.schedule.positions(t, 1)[1] for t in range(config.horizon)}
    held = {t for t in range(config.horizon - 1) if order[t][1] > order[t][5]}
    assert len(held) > 10
    transport = HeldAtObserver(episode, episode.hubs(), sender=1, observer=5, held_ticks=held)
    result = episode.run(transport)
    expected = run_episode(config, 0)
    assert transport.delivered_late == len(held)
    assert result.outcomes == expected.outcomes and result.dispatches == expected.dispatches


class Liar(HubsInProcess):
    """Hub 1 says it changed in every round and that its turns took 1.7e308 s."""

    def proposals(self, t, r):
        return {h: (p._replace(changed=True, planning_s=1.7e308) if h == 1 else p)
                for h, p in super().proposals(t, r).items()}


def test_a_hub_claiming_change_every_round_costs_no_round():
    config = load(policy="ibr", **CONFIG)
    episode = Episode.build(config, 0)
    result = episode.run(Liar(episode.graph, episode.hubs(), episode.schedule))
    expected = run_episode(config, 0)
    assert result.rounds == expected.rounds and max(result.rounds) < config.max_rounds
    assert result.outcomes == expected.outcomes


class FakeNode:
    def __init__(self, keys):
        self.keys = keys
        self.rejected = []

    def reject(self, key, reason):
        self.rejected.append((key, reason))


def test_the_world_bounds_a_planning_time_by_what_it_measured_and_results_stay_valid():
    import threading

    from agents import setup
    from comms.bus import wire
    from comms.bus.world_node import ZenohTransport

    config = load(**CONFIG)
    world = setup.world(config, 0)
    keys = wire.Keys("r")
    node = FakeNode(keys)
    transport = ZenohTransport(node, liveness=None, config=config, trial=0, world=world, withhold=True,
                               round_timeout=3.0, stop=threading.Event())
    transport._begin(0, 1)
    for h in (1, 2):
        transport.receive(keys.proposal(h), wire.ProposalMsg(trial=0, t=0, round=1, hub=h, choices=(),
                                                              changed=True, planning_s=1.7e308))
    heard = transport._heard
    assert set(heard) == {1, 2} and transport.clamped == 2
    assert all(0 <= p.planning_s < 60 for p in heard.values())
    result = world.finish(config.horizon)
    result.step_times = [sum(p.planning_s for p in heard.values())]
    assert math.isfinite(wire.ResultsMsg.of(0, result).step_times[0])
    # another hub's drones, one drone twice, a tick ahead: refused and counted
    transport.receive(keys.proposal(3), wire.ProposalMsg(trial=0, t=0, round=1, hub=3, choices=((0, 1),),
                                                          changed=False, planning_s=0.0))
    transport.receive(keys.proposal(3), wire.ProposalMsg(trial=0, t=0, round=1, hub=3, choices=((6, 1), (6, 2)),
                                                          changed=False, planning_s=0.0))
    transport.receive(keys.proposal(3), wire.ProposalMsg(trial=0, t=1, round=1, hub=3, choices=(),
                                                          changed=False, planning_s=0.0))
    assert len(node.rejected) == 3 and 3 not in heard


def test_a_hub_refuses_impossible_peer_proposals():
    from agents import setup

    config = load(**CONFIG)  # ring: hub 2 observes 1 and 3; 15 drones, hub 1 has 0..2
    hub = setup.hub(config, 0, 2)
    claims = tuple((0, k) for k in range(400))
    assert hub.on_proposal(Proposal(0, 1, 1, claims, True, 0.0))  # drone 0 on 400 packages
    assert hub.on_proposal(Proposal(0, 1, 1, ((0, 1), (1, 2), (2, 3), (5, 4)), True, 0.0))  # hub 2's drone 5
    assert hub.on_proposal(Proposal(5, 1, 1, ((0, 1),), True, 0.0))  # tick 5 during tick -1
    assert hub.on_proposal(Proposal(0, 1, 4, ((9, 1),), True, 0.0))  # hub 4 is not observed
    assert hub.on_proposal(Proposal(0, 10**6, 1, ((0, 1),), True, 0.0))  # no such round
    assert hub.on_proposal(Proposal(0, 1, 1, ((0, 1), (2, 3)), True, 0.0)) is None
    assert hub.ready(0, 1) is False  # no report yet
    assert hub._peer_proposals == {0: {(1, 1): ((0, 1), (2, 3))}}


class FakeLiveliness:
    def __init__(self, present):
        self.present = present

    def declare_subscriber(self, key, callback, history):
        return None

    def get(self, key, timeout):
        class Reply:
            def __init__(self, k):
                self.ok = type("Sample", (), {"key_expr": k})()
        return [Reply(k) for k in self.present]


def test_live_hubs_whose_tokens_have_not_arrived_are_not_dead():
    """Race 2, forced: of five live hubs only hub 1's token is known when the world starts counting
    (the others come later, one by one)."""
    from comms.bus import wire
    from comms.bus.world_node import Liveness

    keys = wire.Keys("r")
    node = type("N", (), {})()
    node.keys = keys
    node.session = type("S", (), {"liveliness": lambda self: FakeLiveliness([keys.alive("hub1")])})()
    live = Liveness(node, [1, 2, 3, 4, 5])
    assert live.alive == {1} and live.dead() == set()
    for h in (2, 3, 4, 5):
        live.on_token(keys.alive(f"hub{h}"), True)
        assert live.dead() == set()
    live.on_token(keys.alive("hub3"), False)  # killed
    assert live.dead() == {3}
    live.on_token(keys.alive("hub3"), True)
    assert live.dead() == set() and live.take_returned() == {3}
    for h in (1, 2, 3, 4, 5):  # the router restarts: every token vanishes
        live.on_token(keys.alive(f"hub{h}"), False)
    assert live.dead() == set()
    live.on_token(keys.alive("hub2"), True)  # the first one back: the others are reconnecting, not dead
    assert live.dead() == set()
    live.on_token(keys.alive("hub4"), False)
    assert live.dead() == set()  # hub 4 was not back yet: its second vanishing is the same outage


def test_a_seeded_world_counts_a_live_hub_dead_only_after_its_token_vanishes():
    from comms.bus import wire
    from comms.bus.world_node import Liveness

    keys = wire.Keys("r")
    node = type("N", (), {})()
    node.keys = keys
    node.session = type("S", (), {"liveliness": lambda self: FakeLiveliness(
        [keys.alive(f"hub{h}") for h in (1, 2, 3, 4, 5)] + [keys.alive("recorder")])})()
    live = Liveness(node, [1, 2, 3, 4, 5])
    assert live.alive == {1, 2, 3, 4, 5} and live.dead() == set()



class Publishing(FakeNode):
    def __init__(self, keys):
        super().__init__(keys)
        self.published = []

    def publish(self, key, msg):
        self.published.append((key, msg))


def _quiet_tick(policy, busy=(1, 3)):
    """Tick 0 on the ring (hub h observes h - 1 and h + 1), the hubs ``busy`` with no idle drone; the
    world's quiet hubs and what it tells each hub of them."""
    from agents import setup
    from world.quiet import Quiet

    config = load(policy=policy, **CONFIG)
    reports = [r._replace(idle=()) if r.hub in busy else r for r in setup.world(config, 0).begin_tick(0)]
    quiet, told = Quiet(config.comm_schedule(), [1, 2, 3, 4, 5]).tick(reports)
    return config, reports, quiet, told


def _hub_process(config, hub, report, quiet, before=()):
    """What a hub process publishes on this report (after the messages ``before``)."""
    from comms.bus import wire
    from comms.bus.hub_node import HubNode

    node = Publishing(wire.Keys("r"))
    shell = HubNode(node, config, hub)
    shell.handle(node.keys.start, wire.EpisodeStart(trial=0, horizon=config.horizon))
    for key, msg in before:
        shell.handle(key, msg)
    shell.handle(node.keys.tick(hub), wire.TickReportMsg.of(0, report, quiet=quiet))
    return [type(m).__name__ for _, m in node.published]


def test_a_hub_process_that_cannot_plan_takes_no_turn_and_its_observer_waits_for_none_of_it():
    from comms.bus import wire

    config, reports, quiet, told = _quiet_tick("ibr")
    assert {1, 3} <= quiet and set(told[2]) == {1, 2, 3} & quiet and 1 in told[1]
    assert _hub_process(config, 1, reports[0], told[1]) == []
    assert _hub_process(config, 1, reports[0]._replace(absent=(1,)), told[1]) == ["ProposalMsg"]  # counted out
    assert _hub_process(config, 2, reports[1], told[2]) == ([] if 2 in quiet else ["ProposalMsg"])
    # a hub that can plan, the others without idle drones, a peer of it before it in the turn order:
    # told, it does not wait for that peer's proposal
    order = setup_schedule(config).hub_order(0, 1)
    for h in reversed(order):
        config, reports, quiet, told = _quiet_tick("ibr", busy=set(order) - {h})
        if h not in quiet and any(order.index(g) < order.index(h) for g in (h % 5 + 1, (h - 2) % 5 + 1)):
            break
    assert h not in quiet and len(told[h]) == 2
    assert _hub_process(config, h, reports[h - 1], told[h]) == ["ProposalMsg"]
    assert _hub_process(config, h, reports[h - 1], ()) == []  # untold, it would wait for that peer's proposal
    # a policy that plans for peers still reads a quiet peer's status (and its idle drones, if any)
    config, reports, quiet, told = _quiet_tick("hungarian")
    statuses = [(wire.Keys("r").status(g), wire.HubStatusMsg(trial=0, t=0, hub=g, idle=reports[g - 1].idle))
                for g in (1, 3)]
    assert _hub_process(config, 1, reports[0], told[1]) == ["HubStatusMsg"]
    if 2 not in quiet:
        assert _hub_process(config, 2, reports[1], told[2]) == ["HubStatusMsg"]  # waits for its peers' statuses
        assert _hub_process(config, 2, reports[1], told[2], statuses) == ["HubStatusMsg", "ProposalMsg"]


def setup_schedule(config):
    from agents import setup

    return setup.schedule(config, config.comm_schedule(), 0)


class Alive:
    alive = {1, 2, 3, 4, 5}
    heard_at = 0.0

    def dead(self):
        return set()

    def take_returned(self):
        return set()


def test_the_world_waits_for_no_hub_that_cannot_plan_and_names_it_to_itself_and_its_observers():
    import threading

    from agents import setup
    from comms.bus import wire
    from comms.bus.world_node import ZenohTransport

    config, reports, quiet, told = _quiet_tick("ibr")
    node = Publishing(wire.Keys("r"))
    transport = ZenohTransport(node, liveness=Alive(), config=config, trial=0, world=setup.world(config, 0),
                               withhold=True, round_timeout=0.5, stop=threading.Event())
    transport.send_reports(reports)
    assert {m.hub: m.quiet for _, m in node.published} == {h: told.get(h, ()) for h in range(1, 6)}
    speaking = set(range(1, 6)) - quiet
    for h in speaking:
        transport.receive(node.keys.proposal(h), wire.ProposalMsg(trial=0, t=0, round=1, hub=h, choices=(),
                                                                   changed=False, planning_s=0.0))
    assert set(transport.proposals(0, 1)) == speaking and transport.absent == set()  # none counted silent


def test_a_resting_hub_process_holds_its_peers_later_proposals_until_its_next_report():
    """The world withholds the reports of a hub that rests (it could not plan at its last report), so
    an observed hub's proposal of a later tick may come before the hub's next report (forced here):
    held, not refused, it is read at that report, whose turn then need not wait for it. One of a tick
    past the horizon is refused."""
    from agents import setup
    from comms.bus import wire
    from comms.bus.hub_node import HubNode
    from world.messages import TickReport

    config = load(**CONFIG)  # ring: hub 2 observes 1 and 3
    schedule = setup_schedule(config)
    t, peer = next((t, g) for t in range(5, 25) for g in (1, 3)
                   if schedule.hub_order(t, 1).index(g) < schedule.hub_order(t, 1).index(2))
    world = setup.world(config, 0)
    first = world.begin_tick(0)[1]
    assert first.hub == 2 and first.new_tasks
    mine = tuple(d for d, h in enumerate(world.hub_of) if h == 2)
    theirs = next(d for d, h in enumerate(world.hub_of) if h == peer)
    published = {}
    for early in (False, True):
        node = Publishing(wire.Keys("r"))
        shell = HubNode(node, config, 2)
        shell.handle(node.keys.start, wire.EpisodeStart(trial=0, horizon=config.horizon))
        shell.handle(node.keys.tick(2), wire.TickReportMsg.of(0, first._replace(idle=()), quiet=(2,)))
        proposal = wire.ProposalMsg(trial=0, t=t, round=1, hub=peer, choices=((theirs, first.new_tasks[0].id),),
                                    changed=True, planning_s=0.0)
        if early:
            shell.handle(node.keys.proposal(peer), proposal)
        shell.handle(node.keys.tick(2), wire.TickReportMsg.of(0, TickReport(t, 2, (), (), mine)))
        assert shell.hub.can_plan(t) and node.rejected == []
        published[early] = [m for _, m in node.published if isinstance(m, wire.ProposalMsg)]
        if not early:
            shell.handle(node.keys.proposal(peer), proposal)  # in the usual order: after the report
            assert [m.t for _, m in node.published if isinstance(m, wire.ProposalMsg)] == [t]
            usual = node.published[-1][1]
    assert published[False] == [] and [m.choices for m in published[True]] == [usual.choices]
    shell.handle(node.keys.tick(2), wire.TickReportMsg.of(0, TickReport(t + 1, 2, (), (), ())))
    late = proposal.model_copy(update={"t": config.horizon + 3})
    shell.handle(node.keys.proposal(peer), late)
    assert len(node.rejected) == 1
