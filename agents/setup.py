"""What every transport builds from a configuration and a trial number.

The world's pieces (its package stream, its travel samples) and the hubs' pieces (map, graph, turn
schedule, policy) come from separate functions, so that a hub process never builds the world.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable

import networkx as nx

from agents.central import CentralPlanner
from agents.hub import Hub
from agents.policy import Policy
from agents.registry import make_policy
from agents.schedule import TurnSchedule
from agents.ties import TieRule
from world.comm_schedule import CommSchedule
from world.config import SimulationConfig
from world.messages import TickReport
from world.optimum import StepWelfare
from world.reference import ReferenceCompat
from world.scenario import Scenario, city_map, depot_locations, package_box
from world.streams import EpisodeStreams
from world.tasks import Task, generate_tasks
from world.world import World, drone_hubs


@functools.lru_cache(maxsize=16)
def scenario_of(depots: int, sensing_radius_km: float, reference: ReferenceCompat = ReferenceCompat()) -> Scenario:
    city = city_map(reference.travel_matrix_order, reference.snap_in_degrees)
    return Scenario(depot_locations(depots), sensing_radius_km, city, reference.degrees_in_cos)


def scenario(config: SimulationConfig) -> Scenario:
    return scenario_of(config.depots, config.sensing_radius_km, config.reference)


def absolute_deadline(config: SimulationConfig) -> bool:
    """Whether the policies' p is F(deadline) (the reference switch, for the policies it concerns)."""
    return config.reference.reads("absolute_deadline_p", config.policy)


def world(config: SimulationConfig, trial: int) -> World:
    streams = EpisodeStreams.of(config.seed, trial)
    where = scenario(config)
    tasks = generate_tasks(
        streams.tasks, package_box(config.depots, config.conflict), initial=config.initial_packages,
        p_new=config.p_new, window=config.window, arrivals_until=min(config.arrivals_until, config.horizon),
        city=where.city,
    )
    return World(where, tasks, config.drones, streams.travel_key, config.spread,
                 config.reference.whole_minute_travel, comm=config.comm_schedule())


def step_welfare(config: SimulationConfig, world: World) -> StepWelfare | None:
    """What records each step against its optimum, if the configuration asks for it."""
    return StepWelfare.of(world, config.planner) if config.poa else None


def schedule(config: SimulationConfig, graph: nx.DiGraph | CommSchedule, trial: int) -> TurnSchedule:
    return TurnSchedule(graph, EpisodeStreams.of(config.seed, trial).schedule_key)


def ties(config: SimulationConfig, trial: int) -> TieRule:
    return TieRule(config.ties, EpisodeStreams.of(config.seed, trial).ties_key)


def hub(config: SimulationConfig, trial: int, h: int, *, graph: nx.DiGraph | CommSchedule | None = None,
        policy: Policy | None = None, turns: TurnSchedule | None = None) -> Hub:
    return hubs(config, trial, (h,), graph=graph, policy=policy, turns=turns)[h]


def hubs(config: SimulationConfig, trial: int, which: Iterable[int] | None = None, *,
         graph: nx.DiGraph | CommSchedule | None = None, policy: Policy | None = None,
         turns: TurnSchedule | None = None) -> dict[int, Hub]:
    """Hubs ``which`` (by default every hub of the graph), sharing the pieces that are the same for
    all of them (a hub holds no state in them)."""
    graph = graph if graph is not None else config.comm_schedule()
    policy = policy or make_policy(config)
    turns = turns or schedule(config, graph, trial)
    tie, absolute, hub_of = ties(config, trial), absolute_deadline(config), drone_hubs(config.drones, config.depots)
    where, spread = scenario(config), config.planner
    return {h: Hub(h, where, graph, policy, turns, spread, tie, absolute, hub_of=hub_of)
            for h in (which if which is not None else CommSchedule.of(graph).hubs)}


def warm(config: SimulationConfig, h: int) -> None:
    """A throwaway hub h takes one turn as large as any of its turns can be (every drone of its own
    idle, every package a trial can have in reach): what a policy loads at its first large turn
    (numba's kernel compiled for exactly the arrays a hub's view hands it, SciPy's solver; nothing
    for the hubs' ranked scans of IBR's welfare max and EDD) is loaded now, before a hub process says
    it is ready, not in the lockstep's first tick. A turn changes
    nothing outside its hub (a policy holds no state; what the scenario remembers is a pure function
    of a location). Under a global-view policy the fleet planner plans, not the hub: nothing to do."""
    scratch = hub(config, 0, h)
    if scratch.policy.global_view:
        return
    where = scenario(config)
    lat, lon = (float(x) for x in where.hubs[h - 1])
    cell = int(where.city.snap(lat, lon)[0])
    reach = config.initial_packages + min(config.arrivals_until, config.horizon)
    tasks = tuple(Task(k, 0, 0.0, float(config.horizon), lat, lon, cell) for k in range(reach))
    idle = tuple(d for d, g in enumerate(drone_hubs(config.drones, config.depots)) if g == h)
    scratch.on_report(TickReport(t=0, hub=h, new_tasks=tasks, arrivals=(), idle=idle))
    scratch.take_turn(0, 1)


def planner(config: SimulationConfig, trial: int, *, policy: Policy | None = None,
            turns: TurnSchedule | None = None) -> CentralPlanner:
    return CentralPlanner(scenario(config), policy or make_policy(config),
                          turns or schedule(config, config.comm_schedule(), trial),
                          config.planner, drone_hubs(config.drones, config.depots), ties(config, trial),
                          absolute_deadline(config))
