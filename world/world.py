"""The world: the clock, the drones' physics and the packages' fate (constraints (1)-(3)).

Only drones idle at their hub can be dispatched. A drone dispatched at t toward package k leaves at t,
arrives at t + tau^f (tau ~ Epan(mu_hk)); if it arrives before the window opens it waits. The first
drone to arrive while the package is open (arrival <= deadline) claims and completes it; a later one
finds it done (a wasted trip); one that arrives after the deadline completes nothing. Every drone flies
back (an independent second sample) and is idle again at the first step at or after its return,
never earlier than t + 1. A package is late when it was never completed in its window.
``whole_minutes`` (a reference behaviour, :mod:`world.reference`): each leg's sample is rounded to
whole minutes and floored at 1 minute, as the reference world samples.

Arrivals are resolved at the first step at or after their time, in the order of their times (ties by
drone number); the episode's end resolves every arrival up to the horizon T.

The world also tells each hub, in its report of t, which packages it and the hubs it observes (the
communication graph's edges) were dispatched to at t - 1: a hub forgets a package as attempted only
when the world dispatched a drone to it, whatever a peer's proposal said.
"""

from __future__ import annotations

import bisect
import functools
import heapq
import itertools
import math
from collections.abc import Mapping, Sequence
from typing import NamedTuple

import numpy as np

from world.comm_schedule import CommSchedule
from world.messages import Arrival, ArrivalOutcome, TickReport
from world.results import EpisodeResult, PackageOutcome
from world.scenario import Scenario
from world.streams import counter_uniform, counter_uniform_words, pack
from world.tasks import Task
from world.travel import Spread, sample_one

OUTBOUND, RETURN = 0, 1
_DRAWN_UP_TO = 1 << 16  # drones x packages whose flights' uniforms a world draws when it is made
_tuple = tuple.__new__
DELIVERED, FOUND_DONE, TOO_LATE = ArrivalOutcome.DELIVERED, ArrivalOutcome.FOUND_DONE, ArrivalOutcome.TOO_LATE


def drone_hubs(drones: int, hubs: int) -> list[int]:
    """Hub (1..H) of each drone (0..n-1): drones split evenly, in blocks, the first hubs taking one more."""
    base, extra = divmod(drones, hubs)
    out: list[int] = []
    for h in range(1, hubs + 1):
        out += [h] * (base + (1 if h <= extra else 0))
    return out


@functools.lru_cache(maxsize=16)
def _legs(n_drones: int) -> tuple[list[tuple[int, int]], np.ndarray]:
    """Each drone's (outbound, return) counter word with package 0, and the same as a read-only
    (leg, drone, 1) array (every world of a fleet's size has them)."""
    legs = [(pack(OUTBOUND, 0, d, 0), pack(RETURN, 0, d, 0)) for d in range(n_drones)]
    words = np.array(legs, dtype=np.uint64).T[:, :, None]
    words.flags.writeable = False
    return legs, words


def _told(comm: CommSchedule | None, hub: int, t: int) -> frozenset[int]:
    """The hubs whose dispatches at tick t the hub learns of: itself and those it observed then."""
    if comm is None:
        return frozenset((hub,))
    return comm.observed(hub, comm.period(max(t, 0))) | {hub}


@functools.lru_cache(maxsize=64)
def _told_in(comm: CommSchedule | None, n_hubs: int) -> tuple[tuple[tuple[frozenset[int], ...], tuple[int, ...]], ...]:
    """Per period: the distinct sets of hub indices whose dispatches a hub learns of (:func:`_told`),
    and each hub's among them (under the complete graph one set for every hub: its attempts named
    once); the same for every world of one schedule."""
    out = []
    for start in [p.start for p in comm.periods] if comm is not None else [0]:
        told = [frozenset(g - 1 for g in _told(comm, h, start)) for h in range(1, n_hubs + 1)]
        distinct = tuple(dict.fromkeys(told))
        out.append((distinct, tuple(distinct.index(s) for s in told)))
    return tuple(out)


def trip(t: int, out: float, back: float, start: float) -> tuple[float, float, int]:
    """A drone dispatched at tick t with these flight times, to a package whose window opens at
    ``start``: when it leaves the package (after waiting for the window), when it is home, and the
    step from which it is idle again (the first at or after its return, never before t + 1)."""
    leaves = t + max(out, start - t)
    return leaves, leaves + back, max(t + 1, math.ceil(leaves + back))


class Flight(NamedTuple):
    """A drone's trip: out at ``depart``, at the package at ``arrive``, away from it at ``leave``
    (after waiting for the window), home at ``back``."""

    task: int
    depart: int
    arrive: float
    leave: float
    back: float


def impossible_proposal(hub: int, choices, hub_of: Sequence[int]) -> str | None:
    """Why the world never takes a proposal of ``hub`` with these (drone, package) ``choices`` (None: it
    may): drones not the hub's (``hub_of``: each drone's hub), or one twice."""
    drones = [d for d, _ in choices]
    if len(set(drones)) != len(drones) or any(not 0 <= d < len(hub_of) or hub_of[d] != hub for d in drones):
        return f"proposal of hub {hub} moves drones that are not its own, or one twice"
    return None


def drone_position(home: tuple[float, float], k: Task, f: Flight, time: float) -> tuple[float, float]:
    """(latitude, longitude) at ``time`` of a drone of the hub at ``home`` whose last flight is ``f``
    (to package ``k``), flying straight lines at constant speed."""
    if time >= f.back:
        return home
    home_lat, home_lon = home
    if time < f.arrive:
        share = max((time - f.depart) / (f.arrive - f.depart), 0.0) if f.arrive > f.depart else 1.0
        return (home_lat + share * (k.lat - home_lat), home_lon + share * (k.lon - home_lon))
    if time < f.leave:
        return (k.lat, k.lon)
    share = (time - f.leave) / (f.back - f.leave) if f.back > f.leave else 1.0
    return (k.lat + share * (home_lat - k.lat), k.lon + share * (home_lon - k.lon))


def drone_positions(hubs: Sequence[tuple[float, float]], hub_of: Sequence[int], tasks: Sequence[Task],
                    flights: Mapping[int, Flight], time: float) -> list[tuple[float, float]]:
    """(latitude, longitude) of every drone at ``time``, given each drone's last flight: at its hub
    (1..H in ``hubs``) unless it is on its way (:func:`drone_position`)."""
    pos = [hubs[h - 1] for h in hub_of]
    for drone, f in flights.items():
        pos[drone] = drone_position(pos[drone], tasks[f.task], f, time)
    return pos


def package_state(k: Task, done: tuple[int, float] | None, t: int) -> str:
    """A revealed package's state at t: delivered (``done``: (drone, time) of its delivery, if any),
    late or open."""
    if done is not None and done[1] <= t:
        return "delivered"
    if k.deadline < t and done is None:
        return "late"
    return "open"


def package_states(tasks: Sequence[Task], completed: Mapping[int, tuple[int, float]], t: int) -> list[tuple[Task, str]]:
    """Every package revealed by t with its state at t (:func:`package_state`; ``completed``: package ->
    (drone, time))."""
    return [(k, package_state(k, completed.get(k.id), t)) for k in tasks if k.reveal <= t]


class World:
    """Pure state machine of one episode; the transports call :meth:`begin_tick` and :meth:`dispatch`."""

    def __init__(self, scenario: Scenario, tasks: list[Task], n_drones: int, travel_key: int,
                 spread: Spread = Spread.STD, whole_minutes: bool = False, comm: CommSchedule | None = None) -> None:
        """``comm``: whose decisions each hub observes, tick by tick (none if not given)."""
        self.scenario = scenario
        self.tasks = tasks
        self.hub_of = drone_hubs(n_drones, scenario.n_hubs)
        self._travel_key = travel_key
        self._factor = spread.half_width_factor()
        self._whole_minutes = whole_minutes
        # the scenario's rows, which the hubs of this process read too (read-only): one computation of each
        rows = scenario.travel_rows([(k.lat, k.lon, k.cell) for k in tasks], spread)
        self._mu: list[list[float]] = [row[0] for row in rows]
        self._visible: list[list[bool]] = [row[2] for row in rows]
        self._by_reveal: dict[int, list[Task]] = {}
        for k in tasks:
            self._by_reveal.setdefault(k.reveal, []).append(k)
        self._reveals = sorted(self._by_reveal)  # the ticks at which some package is revealed
        self._idle_from = [0] * n_drones  # step from which each drone is idle at its hub
        if tasks:
            pack(RETURN, 0, n_drones - 1, len(tasks) - 1)  # every flight's counters in range
        self._legs, leg_words = _legs(n_drones)
        # [leg][drone][package]: the uniform behind each flight leg, drawn at once (a scalar draw is a few
        # dozen big-integer operations, a vectorised one a few numbers), unless there are too many
        self._drawn: list[list[list[float]]] | None = None
        if 0 < n_drones * len(tasks) <= _DRAWN_UP_TO:
            self._drawn = counter_uniform_words(travel_key, leg_words | np.arange(len(tasks), dtype=np.uint64)).tolist()
        self._idle: list[tuple[int, ...]] = []  # per hub, its idle drones, valid for ticks before _idle_until
        self._idle_until = -math.inf  # -inf: not known
        self._away: list[tuple[int, int]] = []  # (idle from, drone) of the drones not in _idle, soonest first
        self.flights: dict[int, Flight] = {}  # each drone's last flight
        self._events: list[tuple[float, int, int]] = []  # (arrival time, drone, task)
        self._completed: dict[int, tuple[int, float]] = {}
        self._open: list[tuple[float, int]] = []  # (deadline, package) of revealed packages
        self.wasted_trips = self.too_late_arrivals = self.dispatches = self.rejected = 0
        self.t = -1
        n_hubs = scenario.n_hubs
        self._hub_indices = range(n_hubs)
        self._hub_numbers = range(1, n_hubs + 1)
        self._comm = comm
        self._scheduled = comm is not None and comm.scheduled
        self._attempted: list[dict[int, int]] = [{} for _ in range(n_hubs)]  # package -> tick, per dispatching hub
        self._fresh: list[list[int]] = [[] for _ in range(n_hubs)]  # ... at the last tick
        self._any_fresh = False
        self._told_in = _told_in(comm, n_hubs)

    @property
    def n_hubs(self) -> int:
        return self.scenario.n_hubs

    @functools.cached_property
    def visible(self) -> np.ndarray:
        """(K, H) whether each hub senses each package (made when first read: the in-process trial reads
        the rows)."""
        return np.array(self._visible, dtype=bool).reshape(len(self.tasks), self.scenario.n_hubs)

    def idle_drones(self, t: int) -> list[int]:
        return [d for d, s in enumerate(self._idle_from) if s <= t]

    def has_active_packages(self, t: int) -> bool:
        """Whether some package revealed by t is still open and not completed (a planning step)."""
        open_ = self._open
        while open_ and (open_[0][0] < t or open_[0][1] in self._completed):
            heapq.heappop(open_)
        return bool(open_)

    def _resolve_until(self, time: float) -> list[Arrival]:
        arrivals = []
        events, completed, tasks = self._events, self._completed, self.tasks
        while events and events[0][0] <= time:
            when, drone, task_id = heapq.heappop(events)
            if task_id in completed:
                outcome = FOUND_DONE
                self.wasted_trips += 1
            elif when > tasks[task_id].deadline:
                outcome = TOO_LATE
                self.too_late_arrivals += 1
            else:
                outcome = DELIVERED
                completed[task_id] = (drone, max(when, tasks[task_id].start))
            arrivals.append(_tuple(Arrival, (drone, task_id, when, outcome)))  # the fields in order
        return arrivals

    def begin_tick(self, t: int) -> list[TickReport]:
        """Advance the clock to t; one report per hub (hubs 1..H in order)."""
        if t != self.t + 1:
            raise ValueError(f"tick {t} after tick {self.t}")
        self.t = t
        events = self._events
        arrivals = self._resolve_until(t) if events and events[0][0] <= t else ()
        new = self._by_reveal.get(t, ())
        for k in new:
            heapq.heappush(self._open, (k.deadline, k.id))
        idle = self._idle_at(t) if t >= self._idle_until else self._idle
        hubs = self._hub_indices
        # every tick makes H reports: with tuple.__new__ and the fields in order (t, hub, new_tasks, arrivals,
        # idle, absent, attempted), a third of the cost of the named tuple's own constructor
        if not (new or arrivals or self._any_fresh):  # few ticks: only the idle drones to tell
            return [_tuple(TickReport, (t, h, (), (), i, (), ())) for h, i in zip(self._hub_numbers, idle)]
        seen: list[tuple[Task, ...]] = [()] * len(hubs)
        if new:
            per_hub: list[list[Task]] = [[] for _ in hubs]
            visible = self._visible
            for k in new:  # each package once in an episode: its row read here, not made into hub lists before
                for h, sensed in enumerate(visible[k.id]):
                    if sensed:
                        per_hub[h].append(k)
            seen = [tuple(tasks) for tasks in per_hub]
        landed: list[tuple[Arrival, ...]] = [()] * len(hubs)
        if arrivals:
            per_hub_arrivals: list[list[Arrival]] = [[] for _ in hubs]
            for a in arrivals:
                per_hub_arrivals[self.hub_of[a.drone] - 1].append(a)
            landed = [tuple(a) for a in per_hub_arrivals]
        attempted: list[tuple[int, ...]] = [()] * len(hubs)
        if self._any_fresh:
            fresh = self._fresh
            told, which = self._told_in[self._comm.period(t - 1) if self._scheduled and self._comm is not None else 0]
            dispatching = [g for g in hubs if fresh[g]]
            names = [tuple(sorted([k for g in dispatching if g in hubs_told for k in fresh[g]])) for hubs_told in told]
            attempted = [names[i] for i in which]
            for g in dispatching:
                fresh[g] = []
            self._any_fresh = False
        return [_tuple(TickReport, (t, h, s, a, i, (), m))
                for h, s, a, i, m in zip(self._hub_numbers, seen, landed, idle, attempted)]

    def quiet_until(self, t: int) -> float:
        """The first tick after t whose reports may differ from t's in more than their arrivals: a
        package revealed, a drone idle again, or (after a dispatch at t) packages attempted; inf if
        none will. The ticks before it may pass with :meth:`pass_tick`."""
        if self._any_fresh:
            return t + 1
        later = bisect.bisect_right(self._reveals, t)
        reveal = self._reveals[later] if later < len(self._reveals) else math.inf
        return min(reveal, self._idle_until)

    def pass_tick(self, t: int) -> None:
        """Advance the clock to t without reports, before :meth:`quiet_until`: what the reports would
        have said only of arrivals, their outcomes are resolved all the same."""
        if t != self.t + 1:
            raise ValueError(f"tick {t} after tick {self.t}")
        if self._any_fresh or t >= self._idle_until or t in self._by_reveal:
            raise ValueError(f"tick {t} has something to report")
        self.t = t
        if self._events and self._events[0][0] <= t:
            self._resolve_until(t)

    def _idle_at(self, t: int) -> list[tuple[int, ...]]:
        """Each hub's drones idle at t: those back by t join them (only then does :meth:`begin_tick`
        ask; a dispatch takes its drone out itself), or all of them made anew when not known."""
        away = self._away
        if self._idle_until == -math.inf:
            per_hub: list[list[int]] = [[] for _ in self._hub_indices]
            away.clear()
            for d, s in enumerate(self._idle_from):
                if s <= t:
                    per_hub[self.hub_of[d] - 1].append(d)
                else:
                    away.append((s, d))
            heapq.heapify(away)
            self._idle = [tuple(drones) for drones in per_hub]
        else:
            while away and away[0][0] <= t:
                d = heapq.heappop(away)[1]
                h = self.hub_of[d] - 1
                self._idle[h] = tuple(sorted(self._idle[h] + (d,)))
        self._idle_until = away[0][0] if away else math.inf
        return self._idle

    def attempted_known(self, hub: int) -> tuple[int, ...]:
        """Every package dispatched so far from ``hub`` or a hub it observes (what a hub that lost its
        state may know again)."""
        return tuple(sorted(k for g in range(1, self.n_hubs + 1) for k, s in self._attempted[g - 1].items()
                            if g in _told(self._comm, hub, s)))

    def check_dispatch(self, hub: int, drone: int, task: int, t: int) -> str | None:
        """Why a dispatch is not allowed, or None (the action set A_i(t) = K_it | {idle})."""
        if not 0 <= drone < len(self.hub_of) or self.hub_of[drone] != hub:
            return f"drone {drone} is not hub {hub}'s"
        if self._idle_from[drone] > t:
            return f"drone {drone} is not idle at its hub"
        if not 0 <= task < len(self.tasks) or self.tasks[task].reveal > t:
            return f"package {task} is not revealed"
        if not self._visible[task][hub - 1]:
            return f"package {task} is outside hub {hub}'s sensing region"
        if not math.isfinite(self._mu[task][hub - 1]):
            return f"package {task} is unreachable from hub {hub}"
        return None

    def flight_times(self, drone: int, task: int) -> tuple[float, float]:
        """The outbound and return times this drone would fly to this package: a pure function of the
        seed, the drone and the package (never of the dispatch time), so a clairvoyant schedule can read
        them before the episode. inf where the package is unreachable from the drone's hub."""
        if not (0 <= task < len(self._mu) and 0 <= drone < len(self._legs)):
            raise ValueError(f"no drone {drone} or no package {task}")
        mu = self._mu[task][self.hub_of[drone] - 1]
        if not math.isfinite(mu):
            return math.inf, math.inf
        return self._fly(drone, task, mu)

    def _fly(self, drone: int, task: int, mu: float) -> tuple[float, float]:
        """:meth:`flight_times` of a drone and package that exist, ``mu`` finite."""
        if self._drawn is not None:
            u_out, u_back = self._drawn[OUTBOUND][drone][task], self._drawn[RETURN][drone][task]
        else:
            out_word, back_word = self._legs[drone]  # pack(leg, 0, drone, 0): the package is the word's low field
            key = self._travel_key
            u_out, u_back = counter_uniform(key, out_word | task), counter_uniform(key, back_word | task)
        out, back = sample_one(u_out, mu, self._factor), sample_one(u_back, mu, self._factor)
        if self._whole_minutes:  # the reference's sampler: whole minutes, at least one
            return max(1.0, float(round(out))), max(1.0, float(round(back)))
        return out, back

    def dispatch(self, t: int, hub: int, choices: tuple[tuple[int, int], ...]) -> list[str]:
        """Send hub's drones; returns the reasons of the dispatches refused (nothing applied for them)."""
        refused = []
        sent = []
        attempted, fresh = self._attempted[hub - 1], self._fresh[hub - 1]
        for drone, task_id in choices:
            why = self.check_dispatch(hub, drone, task_id, t)
            if why is not None:
                refused.append(why)
                self.rejected += 1
                continue
            out, back = self._fly(drone, task_id, self._mu[task_id][hub - 1])  # checked: hub is the drone's
            heapq.heappush(self._events, (t + out, drone, task_id))
            leaves, home, idle_from = trip(t, out, back, self.tasks[task_id].start)
            self.flights[drone] = _tuple(Flight, (task_id, t, t + out, leaves, home))  # the fields in order
            self._idle_from[drone] = idle_from
            if t < self._idle_until:  # no drone is back between the idle drones known and t: one fewer
                heapq.heappush(self._away, (idle_from, drone))
                if idle_from < self._idle_until:
                    self._idle_until = idle_from
            else:
                self._idle_until = -math.inf
            sent.append(drone)
            attempted[task_id] = t
            fresh.append(task_id)
        if sent:
            self.dispatches += len(sent)
            self._any_fresh = True
            if self._idle_until != -math.inf:
                self._idle[hub - 1] = tuple(d for d in self._idle[hub - 1] if d not in sent)
        return refused

    def open_visible(self, hub: int, t: int) -> tuple[Task, ...]:
        """Packages revealed by t, still open and not completed, in hub's region (what it senses now)."""
        return tuple(k for k in self.tasks if k.reveal <= t and k.deadline >= t and self.visible[k.id, hub - 1]
                     and k.id not in self._completed)

    def resync(self, report: TickReport) -> TickReport:
        """The report for a hub that comes back: every package it senses now, and those already
        attempted by it or the hubs it observed at each dispatch (what it was allowed to know)."""
        return report._replace(new_tasks=self.open_visible(report.hub, report.t),
                               attempted=self.attempted_known(report.hub))

    @functools.cached_property
    def hub_locations(self) -> list[tuple[float, float]]:
        """(latitude, longitude) of each hub 1..H."""
        return [(lat, lon) for lat, lon in self.scenario.hubs.tolist()]

    def drone_positions(self, time: float) -> list[tuple[float, float]]:
        """(latitude, longitude) of every drone at ``time`` (:func:`drone_positions`)."""
        return drone_positions(self.hub_locations, self.hub_of, self.tasks, self.flights, time)

    def package_states(self, t: int) -> list[tuple[Task, str]]:
        """Every package revealed by t with its state (:func:`package_states`)."""
        return package_states(self.tasks, self._completed, t)

    def deliveries_since(self, seen: int) -> list[tuple[int, tuple[int, float]]]:
        """(package, (drone, time)) of the deliveries after the first ``seen``, in the order they were resolved."""
        return list(itertools.islice(self._completed.items(), seen, None))

    def finish(self, horizon: int) -> EpisodeResult:
        """Resolve every arrival up to the horizon and account for every package."""
        self._resolve_until(float(horizon))
        outcomes = []
        delivered = 0
        completed = self._completed
        for k in self.tasks:  # by position (task, delivered, drone, time): a third of the keywords' cost
            done = completed.get(k.id)
            if done is not None and done[1] <= horizon:
                outcomes.append(PackageOutcome(k.id, True, done[0], done[1]))
                delivered += 1
            else:
                outcomes.append(PackageOutcome(k.id, False, -1, None))
        return EpisodeResult(
            packages=len(self.tasks),
            delivered=delivered,
            wasted_trips=self.wasted_trips,
            too_late_arrivals=self.too_late_arrivals,
            dispatches=self.dispatches,
            rejected=self.rejected,
            outcomes=tuple(outcomes),
            step_times=[],
            rounds=[],
        )
