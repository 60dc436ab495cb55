import pytest

from agents.hub import Hub
from agents.registry import load_config as load
from comms.local import run_episode


@pytest.mark.parametrize("policy,graph", [("ibr", "complete"), ("ibr", "gamma3"), ("hungarian", "ring"),
                                          ("edd", "star")])
def test_a_hub_is_ready_whenever_the_sequential_order_gives_it_its_turn(monkeypatch, every_message,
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


AT_REST = Hub.at_rest  # before any test replaces it
SCHEDULE = [{"at": 7, "graph": "ring"}, {"at": 15, "graph": "gamma5", "add": [[1, 3]]}, {"at": 35, "graph": "complete"}]
CASES = [("ibr", "complete", "index", None), ("ibr", "ring", "random", None), ("hungarian", "star", "deadline", None),
         ("hungarian", "complete", "index", SCHEDULE), ("edd", "gamma3", "index", None), ("ibr", "empty", "deadline", None)]


def _config(policy, graph, ties, schedule):
    return load(policy=policy, graph=graph, ties=ties, horizon=80, arrivals_until=60, seed=11,
                **({"schedule": schedule} if schedule else {}))


@pytest.mark.parametrize("policy,graph,ties,schedule", CASES)
def test_a_hub_it_calls_at_rest_cannot_plan_after_taking_its_report(monkeypatch, every_message, policy, graph, ties,
                                                                   schedule):
    """Hub.at_rest's promise, on every report of runs in which every hub takes every report: after
    taking it, the hub holds the same packages and cannot plan."""
    rested = []
    original = Hub.take_report

    def take_report(hub, report):
        rests = AT_REST(hub, report)
        if rests:
            hub._book.available(report.t)  # what expires by now is not the report's doing
        held = dict(hub._book._rows)
        plans = original(hub, report)
        if rests:
            rested.append((hub.can_plan(report.t), held != hub._book._rows))
        return plans

    monkeypatch.setattr(Hub, "take_report", take_report)
    run_episode(_config(policy, graph, ties, schedule), 0)
    assert len(rested) > 100 and not any(can or changed for can, changed in rested)


@pytest.mark.parametrize("policy,graph,ties,schedule", CASES)
def test_what_in_process_hubs_hear_unchecked_would_pass_the_checks(monkeypatch, policy, graph, ties, schedule):
    """In-process, the hubs hear each other's statuses and proposals without the checks a message from
    another process takes (:meth:`Hub.on_status`, :meth:`Hub.on_proposal`): every one would pass them."""
    heard = []
    hear_idle, hear_proposal = Hub.hear_idle, Hub.hear_proposal

    def idle(hub, t, peers):
        heard.extend(hub._impossible(g, t, drones) for g, drones in peers.items())
        heard.extend(f"hub {g} has no idle drone" for g, drones in peers.items() if not drones)
        return hear_idle(hub, t, peers)

    def proposal(hub, p):
        heard.append(hub._impossible(p.hub, p.t, [d for d, _ in p.choices]))
        heard.append(None if 1 <= p.round <= hub.policy.max_rounds and p.t == hub.t else f"round {p.round}")
        return hear_proposal(hub, p)

    monkeypatch.setattr(Hub, "hear_idle", idle)
    monkeypatch.setattr(Hub, "hear_proposal", proposal)
    run_episode(_config(policy, graph, ties, schedule), 0)
    assert len(heard) > (20 if graph != "empty" else -1) and not any(heard)


def _counted(monkeypatch, config):
    calls = {"take_report": 0, "take_turn": 0, "hear_proposal": 0}
    for name in calls:
        original = getattr(Hub, name)

        def spy(hub, *args, name=name, original=original):
            calls[name] += 1
            return original(hub, *args)
        monkeypatch.setattr(Hub, name, spy)
    result = run_episode(config, 1)
    return (result.outcomes, result.dispatches, result.rejected, result.rounds, result.welfare, len(result.step_times),
            result.gammas), calls


@pytest.mark.parametrize("policy,graph,ties,schedule", CASES)
def test_what_the_in_process_transport_leaves_out_changes_no_outcome(monkeypatch, as_hub_processes, policy, graph, ties,
                                                                    schedule):
    """Hubs at rest not handed their reports, turns only for hubs that can plan, proposals only to
    them: the same packages' fates, dispatches and rounds as when every hub takes every message."""
    config = _config(policy, graph, ties, schedule).model_copy(update={"poa": True})
    with monkeypatch.context() as m:
        lean, lean_calls = _counted(m, config)
    with monkeypatch.context() as m:
        as_hub_processes(m)
        full, full_calls = _counted(m, config)
    assert repr(lean) == repr(full)  # repr: an undelivered package's time is nan
    # hub processes take turns exactly where the in-process hubs do: the world's quiet hubs are
    # exactly those that cannot plan when every hub takes every report
    assert full_calls["take_report"] == 5 * config.horizon and full_calls["take_turn"] == lean_calls["take_turn"] > 0
    assert lean_calls["take_report"] < full_calls["take_report"]
    assert lean_calls["hear_proposal"] <= full_calls["hear_proposal"] / 2


LIST_CASES = [dict(policy="ibr"), dict(policy="ibr", welfare="at-least-one", graph="ring", ties="random"),
         dict(policy="edd", graph="star", ties="deadline"), dict(policy="hungarian"),
         dict(policy="hungarian", graph="gamma3", ties="random"),
         dict(policy="hungarian", depots=10, drones=100, horizon=60, ties="deadline"),
         dict(policy="ibr", depots=10, drones=100, horizon=60), dict(policy="edd", depots=10, drones=100, horizon=60)]


@pytest.mark.parametrize("case", LIST_CASES, ids=lambda c: "-".join(map(str, c.values())))
def test_a_small_turn_offers_as_lists_the_numbers_of_its_view(monkeypatch, case):
    from agents.policy import ViewLists

    offered = []
    original = Hub._lists

    def lists(hub, t, drones, cols, claims, pending, current):
        made = original(hub, t, drones, cols, claims, pending, current)
        assert made == ViewLists.of(hub._view(t, drones, cols, claims, pending, current))
        offered.append(bool(claims) + 2 * bool(pending) + 4 * (current is not None))
        return made

    monkeypatch.setattr(Hub, "_lists", lists)
    run_episode(load(seed=3, **case), 0)
    # claims, pending drones and earlier rounds' choices each appear where the policy reads them
    wanted = {"ibr": {1, 4}, "edd": {1}, "hungarian": {1, 2}}[case["policy"]]
    assert all(any(o & bit for o in offered) for bit in wanted)


@pytest.mark.parametrize("case", LIST_CASES, ids=lambda c: "-".join(map(str, c.values())))
def test_outcomes_are_those_of_views_and_scipy_alone(monkeypatch, case):
    """The lists (at any size for IBR and EDD: one row's short scans), and Hungarian's enumeration of
    small assignments, change no outcome."""
    from agents import hub, hungarian
    from agents.edd import EDD
    from agents.ibr import IBR

    config = load(seed=3, **case)
    fast = run_episode(config, 1)
    monkeypatch.setattr(hub, "LIST_PAIRS", 0)
    monkeypatch.setattr(hungarian, "LIST_PAIRS", 0)
    monkeypatch.setattr(IBR, "list_pairs", 0)
    monkeypatch.setattr(EDD, "list_pairs", 0)
    slow = run_episode(config, 1)
    assert fast.outcomes == slow.outcomes and fast.dispatches == slow.dispatches and fast.rounds == slow.rounds


@pytest.mark.parametrize("case", [dict(), dict(depots=10, drones=100, horizon=60), dict(graph="ring", ties="deadline"),
                                  dict(welfare="at-least-one", graph="star")],
                         ids=lambda c: "-".join(map(str, c.values())) or "default")
def test_a_hub_keeps_a_settled_proposal_without_asking_the_policy(monkeypatch, case):
    """IBR under welfare max settles: a turn that reads the claims of the hub's last turn of the tick
    keeps that turn's proposal without asking the policy, with the outcomes of asking it every turn.
    Under at-least-one it does not settle, and every turn asks."""
    from agents.ibr import IBR

    def counted(m, config):
        calls = [0]
        for name in ("respond", "respond_lists"):
            original = getattr(IBR, name)

            def spy(policy, view, original=original):
                calls[0] += 1
                return original(policy, view)
            m.setattr(IBR, name, spy)
        result = run_episode(config, 1)
        return (result.outcomes, result.dispatches, result.rounds), calls[0]

    config = load(seed=3, policy="ibr", **case)
    with monkeypatch.context() as m:
        kept, fewer = counted(m, config)
    with monkeypatch.context() as m:
        m.setattr(IBR, "settles", False)
        asked, every = counted(m, config)
    assert kept == asked
    if case.get("welfare") == "at-least-one":
        assert fewer == every > 0
    else:
        assert 0 < fewer < every * 0.9
