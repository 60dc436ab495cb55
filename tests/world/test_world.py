import math
from collections import defaultdict

import pytest

from agents.registry import load_config as load
from comms.local import Episode, run_episode
from world.messages import ArrivalOutcome
from world.scenario import Scenario, city_map, depot_locations
from world.tasks import Task
from world.world import World, drone_hubs


class Recorder:
    """Wraps World.dispatch to keep every applied flight."""

    def __init__(self, monkeypatch):
        self.flights = []  # (t, hub, drone, task, idle_from)
        original = World.dispatch
        rec = self

        def dispatch(world, t, hub, choices):
            refused = original(world, t, hub, choices)
            for drone, task in choices:
                rec.flights.append((t, hub, drone, task, world._idle_from[drone]))
            return refused

        monkeypatch.setattr(World, "dispatch", dispatch)


def test_drones_split_evenly():
    assert drone_hubs(15, 5) == [1] * 3 + [2] * 3 + [3] * 3 + [4] * 3 + [5] * 3
    hubs = drone_hubs(17, 5)
    assert [hubs.count(h) for h in range(1, 6)] == [4, 4, 3, 3, 3]


@pytest.mark.parametrize("policy,graph", [("ibr", "complete"), ("ibr", "empty"), ("edd", "ring"),
                                          ("hungarian", "star")])
def test_conservation_and_no_double_booking(monkeypatch, policy, graph):
    rec = Recorder(monkeypatch)
    result = run_episode(load(policy=policy, graph=graph, seed=11), trial=0)
    # every package ends exactly once, in time or late
    assert len(result.outcomes) == result.packages
    assert len({o.task for o in result.outcomes}) == result.packages
    assert result.delivered + result.late == result.packages
    assert result.rejected == 0
    # no drone is dispatched while away: its flights do not overlap
    per_drone = defaultdict(list)
    for t, hub, drone, task, idle_from in rec.flights:
        per_drone[drone].append((t, idle_from))
    for flights in per_drone.values():
        for (t0, back0), (t1, _) in zip(flights, flights[1:]):
            assert t1 >= back0 > t0
    # every delivery was made by a drone that flew to that package
    flown = {(drone, task) for _, _, drone, task, _ in rec.flights}
    for o in result.outcomes:
        if o.delivered:
            assert (o.drone, o.task) in flown


def test_first_arrival_claims_and_later_ones_are_wasted():
    scenario = Scenario(depot_locations(5))
    lat, lon = (scenario.hubs[0] + scenario.hubs[1]) / 2  # between hubs 1 and 2, seen by both
    task = Task(id=0, reveal=0, start=5.0, deadline=150.0, lat=float(lat), lon=float(lon), cell=int(city_map().snap(lat, lon)[0]))
    world = World(scenario, [task], 15, travel_key=7)
    world.begin_tick(0)
    assert world.dispatch(0, 1, ((0, 0),)) == [] and world.dispatch(0, 2, ((3, 0),)) == []
    arrivals = [a for t in range(1, 200) for r in world.begin_tick(t) for a in r.arrivals]
    first, second = sorted(arrivals, key=lambda a: a.time)
    assert first.outcome is ArrivalOutcome.DELIVERED and second.outcome is ArrivalOutcome.FOUND_DONE
    result = world.finish(200)
    assert result.delivered == 1 and result.wasted_trips == 1
    assert result.outcomes[0].drone == first.drone
    assert result.outcomes[0].time == max(first.time, task.start)


def test_a_drone_arriving_after_the_window_delivers_nothing():
    scenario = Scenario(depot_locations(5))
    lat, lon = scenario.hubs[0] + 0.02
    task = Task(id=0, reveal=0, start=0.5, deadline=0.6, lat=float(lat), lon=float(lon), cell=int(city_map().snap(lat, lon)[0]))
    world = World(scenario, [task], 5, travel_key=1)
    world.begin_tick(0)
    world.dispatch(0, 1, ((0, 0),))
    result = world.finish(200)
    assert result.delivered == 0 and result.too_late_arrivals == 1 and result.late == 1


def test_a_dispatch_outside_the_action_set_is_refused():
    episode = Episode.build(load(seed=2), trial=0)
    world = episode.world
    world.begin_tick(0)
    far = next(k for k in world.tasks if not world.visible[k.id, 0])
    assert world.dispatch(0, 1, ((0, far.id),)) == [f"package {far.id} is outside hub 1's sensing region"]
    assert "not hub 1's" in world.dispatch(0, 1, ((5, 0),))[0]
    future = next(k for k in world.tasks if k.reveal > 0)
    assert "not revealed" in world.dispatch(0, 2, ((3, future.id),))[0]
    assert world.rejected == 3 and world.dispatches == 0


def test_same_seed_gives_identical_episodes_and_other_seeds_differ():
    c = load(seed=9)
    a, b = run_episode(c, 1), run_episode(c, 1)
    assert a.outcomes == b.outcomes and a.rounds == b.rounds
    assert run_episode(load(seed=10), 1).outcomes != a.outcomes


def test_travel_samples_are_common_random_numbers():
    """The same drone flying to the same package draws the same time, whatever the policy did before."""
    w1 = Episode.build(load(seed=4), 0).world
    w2 = Episode.build(load(seed=4, policy="edd"), 0).world
    for w in (w1, w2):
        w.begin_tick(0)
    k = next(k for k in w1.tasks if w1.visible[k.id, 0])
    w1.dispatch(0, 1, ((0, k.id),))
    w2.dispatch(0, 1, ((0, k.id),))
    assert w1._events == w2._events and w1._idle_from == w2._idle_from
    assert math.isfinite(w1._events[0][0])


def test_a_tick_passes_without_reports_only_until_they_would_bring_something_new():
    world = Episode.build(load(seed=3), trial=0).world
    world.begin_tick(0)
    later = sorted({k.reveal for k in world.tasks if k.reveal > 0})
    assert world.quiet_until(0) == later[0]  # every drone idle: the next reveal
    for t in range(1, later[0]):
        world.pass_tick(t)
    with pytest.raises(ValueError, match="something to report"):
        world.pass_tick(later[0])
    t = later[0]
    world.begin_tick(t)
    k = next(k for k in world.tasks if k.reveal <= t and world.visible[k.id, 0])
    assert world.dispatch(t, 1, ((0, k.id),)) == []
    assert world.quiet_until(t) == t + 1  # the next report names the attempt
    with pytest.raises(ValueError, match="something to report"):
        world.pass_tick(t + 1)
    world.begin_tick(t + 1)
    assert world.quiet_until(t + 1) == min(min(r for r in later if r > t + 1), world._idle_from[0])


def test_passed_ticks_resolve_the_arrivals_reported_ticks_would():
    def episode(passing):
        world = Episode.build(load(seed=6, arrivals_until=0), trial=0).world  # every package revealed at 0
        world.begin_tick(0)
        sent = [(d, k.id) for d, k in zip(range(3), (k for k in world.tasks if world.visible[k.id, 0]))]
        world.dispatch(0, 1, tuple(sent))
        world.begin_tick(1)
        until = world.quiet_until(1)
        for t in range(2, min(until, 200)):
            world.pass_tick(t) if passing else world.begin_tick(t)
        assert until > 3 and world._completed  # some arrival resolved while ticks passed
        return world._completed, world.finish(200)

    assert episode(True) == episode(False)


@pytest.mark.parametrize("policy", ["ibr", "hungarian"])
def test_the_reports_name_exactly_the_drones_idle_at_their_hub(policy, monkeypatch):
    """The idle drones a report names are kept across ticks and dispatches: always those idle now."""
    begin_tick = World.begin_tick
    checked = []

    def checking(world, t):
        reports = begin_tick(world, t)
        idle = world.idle_drones(t)
        assert [r.idle for r in reports] == [tuple(d for d in idle if world.hub_of[d] == h)
                                             for h in range(1, world.n_hubs + 1)]
        checked.append(t)
        return reports

    monkeypatch.setattr(World, "begin_tick", checking)
    result = run_episode(load(policy=policy, seed=8), 0)
    assert result.dispatches > 20 and len(checked) > 50


def test_a_dispatch_for_another_tick_than_the_clocks_leaves_the_reported_idle_drones_exact():
    world = Episode.build(load(seed=2), trial=0).world
    world.begin_tick(0)
    first, second = [k for k in world.tasks if k.reveal == 0 and world.visible[k.id, 0]][:2]
    assert world.dispatch(0, 1, ((0, first.id),)) == []
    back = world._idle_from[0]
    world.begin_tick(1)
    assert world.dispatch(back, 1, ((0, second.id),)) == []  # drone 0 away at the clock's tick, idle at back
    for t in range(2, world._idle_from[0] + 2):
        idle = world.idle_drones(t)
        assert world.begin_tick(t)[0].idle == tuple(d for d in idle if world.hub_of[d] == 1)


@pytest.mark.parametrize("case", [dict(), dict(depots=10, drones=100, seed=2), dict(spread="half-width", seed=7)])
def test_flight_times_drawn_when_the_world_is_made_are_the_counter_hash_of_each_leg(monkeypatch, case):
    """A world draws every flight leg's uniform at once; each is the scalar hash of (leg, drone,
    package), as a world too large to draw them ahead computes it at each flight."""
    import world.world as world_module
    from world.streams import counter_uniform, pack
    from world.travel import sample_one

    drawn = Episode.build(load(**case), 0).world
    assert drawn._drawn is not None
    monkeypatch.setattr(world_module, "_DRAWN_UP_TO", 0)
    one_by_one = Episode.build(load(**case), 0).world
    assert one_by_one._drawn is None
    factor = drawn._factor
    for drone in range(len(drawn.hub_of)):
        for k in drawn.tasks:
            times = drawn.flight_times(drone, k.id)
            assert times == one_by_one.flight_times(drone, k.id)
            mu = drawn._mu[k.id][drawn.hub_of[drone] - 1]
            if math.isfinite(mu):
                assert times == tuple(sample_one(counter_uniform(drawn._travel_key, pack(leg, 0, drone, k.id)), mu,
                                                 factor) for leg in (0, 1))
            else:
                assert times == (math.inf, math.inf)
    with pytest.raises(ValueError, match="no drone"):
        drawn.flight_times(len(drawn.hub_of), 0)
    with pytest.raises(ValueError, match="no package"):
        drawn.flight_times(0, -1)


def test_the_tuples_built_positionally_have_their_fields_in_that_order():
    """The world and its clock build these with ``tuple.__new__`` and the values in this order (a third
    of the named constructor's cost): a field added or moved must change those lines too
    (world/world.py, world/clock.py, agents/hub.py)."""
    from agents.policy import ViewLists
    from world.messages import Arrival, Commit, Proposal, TickReport
    from world.world import Flight

    assert Arrival._fields == ("drone", "task", "time", "outcome")
    assert TickReport._fields == ("t", "hub", "new_tasks", "arrivals", "idle", "absent", "attempted")
    assert Flight._fields == ("task", "depart", "arrive", "leave", "back")
    assert Commit._fields == ("t", "rounds", "absent")
    assert Proposal._fields == ("t", "round", "hub", "choices", "changed", "planning_s")
    assert ViewLists._fields == ("t", "drones", "tasks", "deadlines", "p", "current", "claim_best", "claim_fail",
                                 "pending_drones", "pending")
