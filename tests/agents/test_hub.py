import pytest

from agents.hub import Hub
from agents.registry import load_config as load
from comms.local import run_episode


@pytest.mark.parametrize("policy,graph", [("ibr", "complete"), ("ibr", "gamma3"), ("hungarian", "ring"),
                                          ("edd", "star")])
def test_a_hub_is_ready_whenever_the_sequential_order_gives_it_its_turn(monkeypatch, every_proposal_delivered,
                                                                           policy, graph):
    """The Zenoh hubs act when Hub.ready says so; it must never wait for something the sequential
    turn order would not have delivered by then (that would deadlock the deployment)."""
    turns = []
    original = Hub.take_turn

    def take_turn(hub, t, r):
        turns.append(hub.ready(t, r))
        return original(hub, t, r)

    monkeypatch.setattr(Hub, "take_turn", take_turn)
    run_episode(load(policy=policy, graph=graph, seed=5, horizon=80), 0)
    assert turns and all(turns)


def test_a_hub_waits_for_the_proposals_it_reads():
    from agents import setup
    from world.messages import Proposal

    config = load(graph="complete", seed=1)
    episode_world = setup.world(config, 0)
    reports = episode_world.begin_tick(0)
    hubs = {h: setup.hub(config, 0, h) for h in range(1, 6)}
    for report in reports:
        hubs[report.hub].on_report(report)
    order = setup.schedule(config, config.comm_graph(), 0).hub_order(0, 1)
    first, second = hubs[order[0]], hubs[order[1]]
    assert first.ready(0, 1) and not second.ready(0, 1)
    second.on_proposal(Proposal(0, 1, order[0], (), False, 0.0))
    assert second.ready(0, 1)
