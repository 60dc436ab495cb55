"""The benchmark's baseline: a plain Python loop of the same model, as anyone would first write it.

One process, no hubs, no messages, no arrays on the planning path: a centralised IBR (Algorithm 1
over every idle drone) on dictionaries, and the world's rules written out inline. It draws the same
packages, travel samples, turn order and tie order as the project (common random numbers), so under
the complete graph its outcomes are the project's package by package (tested); ``mrta bench``
times it beside ``mrta simulate`` in the same run. It is not used by any command that simulates.
"""

from __future__ import annotations

import heapq
import math
import time

from agents import setup
from world.config import SimulationConfig
from world.results import PackageOutcome
from world.streams import EpisodeStreams, counter_uniform, counter_uniform_array, pack
from world.world import drone_hubs

_HUB_ORDER, _DRONE_ORDER = 1, 2  # the turn schedule's counters (comms/protocol.py)
_OUTBOUND, _RETURN = 0, 1  # the world's travel-sample counters (world/world.py)


def _success(slack: float, mu: float, factor: float) -> float:
    """F(slack; mu) for the Epanechnikov travel time (0 if unreachable)."""
    if math.isinf(mu):
        return 0.0
    z = (slack - mu) * (min(1.0 / (mu * factor), 1e300) if mu > 0.0 else 1e300)
    z = max(-1.0, min(1.0, z))
    return 0.5 + z * (0.75 - 0.25 * z * z)


def _leg(key: int, leg: int, drone: int, task: int, mu: float, factor: float) -> float:
    u = counter_uniform(key, pack(leg, 0, drone, task))
    return mu + mu * factor * 2.0 * math.sin(math.asin(2.0 * u - 1.0) / 3.0)


def plain_trial(config: SimulationConfig, trial: int) -> tuple[tuple[PackageOutcome, ...], list[float]]:
    """One trial of centralised IBR under full communication: every package's outcome, and the
    planning time of each step with an open package (the reference protocol)."""
    if config.policy != "ibr" or config.graph != "complete":
        raise ValueError("the plain loop is centralised IBR under the complete graph")
    scenario = setup.scenario(config)
    tasks = setup.world(config, trial).tasks  # the same package stream
    streams = EpisodeStreams.of(config.seed, trial)
    mu_matrix, sensed = scenario.mean_travel([k.lat for k in tasks], [k.lon for k in tasks], [k.cell for k in tasks])
    mu = {k.id: mu_matrix[k.id].tolist() for k in tasks}
    visible = {k.id: sensed[k.id].tolist() for k in tasks}
    world_factor = config.spread.half_width_factor()
    planner_factor = config.planner.half_width_factor()
    hub_of = drone_hubs(config.drones, config.depots)
    hubs = list(range(1, config.depots + 1))

    idle_from = {d: 0 for d in range(config.drones)}
    events: list[tuple[float, int, int]] = []
    completed: dict[int, tuple[int, float]] = {}
    attempted: set[int] = set()
    step_times = []
    for t in range(config.horizon):
        while events and events[0][0] <= t:
            when, drone, k = heapq.heappop(events)
            if k not in completed and when <= tasks[k].deadline:
                completed[k] = (drone, max(when, tasks[k].start))
        started = time.perf_counter()
        revealed = [k for k in tasks if k.reveal <= t]
        idle = [d for d in range(config.drones) if idle_from[d] <= t]
        available = [k for k in revealed if k.id not in attempted and k.deadline >= t]
        if config.ties == "deadline":
            available.sort(key=lambda k: (k.deadline, k.id))
        elif config.ties == "random" and len(available) > 1:
            u = counter_uniform_array(streams.ties_key, t, [k.id for k in available]).tolist()
            available = [k for _, k in sorted(zip(u, available), key=lambda pair: pair[0])]
        p = {(d, k.id): _success(k.deadline - t, mu[k.id][hub_of[d] - 1], planner_factor)
             if visible[k.id][hub_of[d] - 1] else 0.0
             for d in idle for k in available}
        choice: dict[int, int] = {}
        for r in range(1, config.max_rounds + 1 if idle and available else 1):
            order = sorted(hubs, key=lambda h: counter_uniform(streams.schedule_key, pack(_HUB_ORDER, r, h, t)))
            drones = []
            for h in order:
                mine = [d for d in idle if hub_of[d] == h]
                drones += sorted(mine, key=lambda d: counter_uniform(streams.schedule_key, pack(_DRONE_ORDER, r, d, t)))
            changed = False
            for d in drones:
                best_task, best_gain = None, 0.0
                for package in available:
                    others = [p[j, package.id] for j in drones if j != d and choice.get(j) == package.id]
                    if config.welfare == "max":
                        gain = p[d, package.id] - max(others, default=0.0)
                    else:
                        gain = p[d, package.id] * math.prod(1.0 - q for q in others)
                    if gain > best_gain:
                        best_task, best_gain = package.id, gain
                if choice.get(d) != best_task:
                    changed = True
                if best_task is None:
                    choice.pop(d, None)
                else:
                    choice[d] = best_task
            if not changed:
                break
        planning = time.perf_counter() - started
        if any(k.deadline >= t and k.id not in completed for k in revealed):
            step_times.append(planning)
        for d, k in choice.items():
            attempted.add(k)
            task, m = tasks[k], mu[k][hub_of[d] - 1]
            out = _leg(streams.travel_key, _OUTBOUND, d, k, m, world_factor)
            back = _leg(streams.travel_key, _RETURN, d, k, m, world_factor)
            heapq.heappush(events, (t + out, d, k))
            leaves = t + max(out, task.start - t)
            idle_from[d] = max(t + 1, math.ceil(leaves + back))
    while events and events[0][0] <= config.horizon:
        when, drone, k = heapq.heappop(events)
        if k not in completed and when <= tasks[k].deadline:
            completed[k] = (drone, max(when, tasks[k].start))
    outcomes = []
    for package in tasks:
        done = completed.get(package.id)
        if done is not None and done[1] <= config.horizon:
            outcomes.append(PackageOutcome(task=package.id, delivered=True, drone=done[0], time=done[1]))
        else:
            outcomes.append(PackageOutcome(task=package.id, delivered=False, drone=-1, time=None))
    return tuple(outcomes), step_times
