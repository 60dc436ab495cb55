"""Per episode: the most packages the fleet could have delivered in time, knowing everything in advance.

An upper bound on every policy's deliveries, solved with OR-Tools CP-SAT. The clairvoyant planner knows
every package (reveal time, location, window) and every flight time the world would draw: the world's
travel samples are a pure function of (seed, drone, package, leg), never of the dispatch time
(:meth:`world.world.World.flight_times`), so each (drone, package) pair has one outbound time o and
one return time b, whenever it flies. The rules are the world's:

- a drone leaves its hub only at an integer tick s with reveal_k <= s < T, and only when idle there;
- it arrives at s + o, waits if the window has not opened, and delivers if s + o <= deadline_k and
  the completion time max(s + o, start_k) is within the horizon T (what the world counts);
- it flies back and is idle again from the tick :func:`world.world.trip` gives (the first step at or
  after its return, never before s + 1): the very function the world's dispatch uses.

Only the first arrival delivers, so a plan sends at most one drone to a package (a second one could
only waste its time). The model: one optional interval per (drone, package) pair that can deliver,
starting at s in the ticks where it would deliver and ending at the idle tick, which is
max(s + D, E) with D = max(1, ceil(o + b)) and E = ceil(start_k + b) (an early arrival waits);
no overlap of a drone's intervals; at most one interval per package; maximise the intervals present.
The closed form is checked against :func:`world.world.trip` for every departure tick of every pair;
where floating point makes them differ, that pair's end is given tick by tick (an element constraint).

Sensing: by default a drone may take only packages its hub senses (as the world allows it), which
keeps the bound the best that any policy of this model could do with perfect foresight and perfect
coordination. ``sensing=False`` drops that limit too (any hub may serve any reachable package), a
looser bound that says what the sensing regions themselves cost.

Under a time limit the solver returns its best plan and its proven bound: an upper bound on every
policy's deliveries is the bound, whatever the time limit (equal to the plan's value when proven).
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable
from dataclasses import dataclass

from ortools.sat.python import cp_model

from world.results import EpisodeResult
from world.world import World, trip


@dataclass(frozen=True, slots=True)
class Trip:
    """A delivering trip drone -> task, departing at a tick in [first, last]; ``ends[i]``: the idle
    tick when it departs at first + i; ``go_back`` = max(1, ceil(o + b)) and ``wait_end`` =
    ceil(start + b), of which the ends are max(s + go_back, wait_end) barring floating point."""

    drone: int
    task: int
    first: int
    last: int
    ends: tuple[int, ...]
    go_back: int
    wait_end: int

    @property
    def closed_form(self) -> bool:
        """Whether max(s + go_back, wait_end) is the world's idle tick for every departure tick s."""
        return all(end == max(s + self.go_back, self.wait_end) for s, end in enumerate(self.ends, self.first))

    def end(self, depart: int) -> int:
        return self.ends[depart - self.first]

    @property
    def departures(self) -> list[int]:
        """The departure ticks worth considering: one whose idle tick a later one matches (an early
        drone waiting for the window) is dominated by that later one (a sub-interval), so it is left out."""
        return [s for s, end in enumerate(self.ends, self.first) if s == self.last or self.end(s + 1) > end]


def trips(world: World, horizon: int, *, sensing: bool = True) -> list[Trip]:
    """Every (drone, package) pair that delivers for some departure tick, with those ticks."""
    out: list[Trip] = []
    for drone, hub in enumerate(world.hub_of):
        for k in world.tasks:
            if sensing and not world.visible[k.id, hub - 1]:
                continue
            go, back = world.flight_times(drone, k.id)
            if not math.isfinite(go) or max(k.start, k.reveal + go) > horizon:
                continue

            def delivers(s: int, go: float = go, deadline: float = k.deadline, start: float = k.start) -> bool:
                return s + go <= deadline and max(s + go, start) <= horizon

            last = min(horizon - 1, math.floor(min(k.deadline, horizon) - go))
            while last >= k.reveal and not delivers(last):
                last -= 1
            while last + 1 <= horizon - 1 and delivers(last + 1):
                last += 1
            if last < k.reveal:
                continue
            ends = tuple(trip(s, go, back, k.start)[2] for s in range(k.reveal, last + 1))
            out.append(Trip(drone, k.id, k.reveal, last, ends, max(1, math.ceil(go + back)),
                            math.ceil(k.start + back)))
    return out


@dataclass(frozen=True)
class Clairvoyant:
    """The solver's answer for one episode."""

    delivered: int  # the best plan's deliveries
    bound: int  # proven upper bound on any plan's deliveries (= delivered when proven)
    proven: bool
    solve_time_s: float
    plan: tuple[tuple[int, int, int], ...]  # (tick, drone, package) of the best plan's dispatches
    trips: int  # candidate (drone, package) pairs in the model

    @property
    def gap(self) -> float:
        """(bound - delivered) / bound: 0 when proven optimal."""
        return (self.bound - self.delivered) / self.bound if self.bound else 0.0


def model(candidates: list[Trip]) -> tuple[cp_model.CpModel, list[tuple[Trip, cp_model.IntVar, cp_model.IntVar]]]:
    m = cp_model.CpModel()
    chosen = []
    per_drone: dict[int, list] = {}
    per_task: dict[int, list] = {}
    for c in candidates:
        x = m.new_bool_var(f"x_{c.drone}_{c.task}")
        s = m.new_int_var_from_domain(cp_model.Domain.from_values(c.departures), f"s_{c.drone}_{c.task}")
        e = m.new_int_var(min(c.ends), max(c.ends), f"e_{c.drone}_{c.task}")
        if c.closed_form:
            m.add_max_equality(e, [s + c.go_back, c.wait_end])
        else:
            m.add_element(s - c.first, list(c.ends), e)
        sizes = [end - s_ for s_, end in enumerate(c.ends, c.first)]
        size = m.new_int_var(min(sizes), max(sizes), f"d_{c.drone}_{c.task}")
        per_drone.setdefault(c.drone, []).append(m.new_optional_interval_var(s, size, e, x, f"i_{c.drone}_{c.task}"))
        per_task.setdefault(c.task, []).append(x)
        chosen.append((c, x, s))
    for trips_of in per_drone.values():
        m.add_no_overlap(trips_of)
    for xs in per_task.values():
        m.add_at_most_one(xs)
    m.maximize(sum(x for _, x, _ in chosen))
    return m, chosen


def solve(world: World, horizon: int, *, time_limit_s: float = 10.0, sensing: bool = True,
          workers: int = 1, seed: int = 0) -> Clairvoyant:
    """The clairvoyant optimum of an episode's world (the world is only read, never run)."""
    started = time.perf_counter()
    candidates = trips(world, horizon, sensing=sensing)
    if not candidates:
        return Clairvoyant(0, 0, True, time.perf_counter() - started, (), 0)
    m, chosen = model(candidates)
    solver = cp_model.CpSolver()
    solver.parameters.max_time_in_seconds = time_limit_s
    solver.parameters.num_workers = workers
    solver.parameters.random_seed = seed
    status = solver.solve(m)
    elapsed = time.perf_counter() - started
    # each package is delivered at most once: a bound whatever the solver reached before its time limit
    # (a search stopped before presolve reports an objective bound of 0, which bounds nothing)
    reachable = len({c.task for c in candidates})
    if status not in (cp_model.OPTIMAL, cp_model.FEASIBLE):
        # no plan within the time limit (the empty plan is feasible, so this is only a timeout)
        return Clairvoyant(0, reachable, False, elapsed, (), len(candidates))
    plan = tuple(sorted((solver.value(s), c.drone, c.task) for c, x, s in chosen if solver.value(x)))
    delivered = len(plan)
    bound = delivered if status == cp_model.OPTIMAL else min(reachable, max(delivered, math.floor(
        solver.best_objective_bound + 1e-6)))
    return Clairvoyant(delivered, bound, status == cp_model.OPTIMAL, elapsed, plan, len(candidates))


def replay(world: World, horizon: int, plan: Iterable[tuple[int, int, int]]) -> EpisodeResult:
    """Run a fresh world with the plan's dispatches (tick, drone, package) and nothing else: what the
    world itself makes of the plan (the check that the model's rules are the world's)."""
    by_tick: dict[int, list[tuple[int, int]]] = {}
    for t, drone, task in plan:
        by_tick.setdefault(t, []).append((drone, task))
    for t in range(horizon):
        world.begin_tick(t)
        for drone, task in sorted(by_tick.get(t, ())):
            if world.dispatch(t, world.hub_of[drone], ((drone, task),)):
                raise ValueError(f"the plan's dispatch of drone {drone} to package {task} at {t} is refused")
    return world.finish(horizon)
