"""The in-process transport: world and hubs in one process, messages on an in-memory bus.

The bus applies the communication graph exactly as the Zenoh router's access-control rules do: a
hub's status and proposals reach the hubs that observe it and the world, nobody else. Hubs of one
phase of the turn protocol compute their proposals before any of them is delivered, as they would
in separate processes.
"""

from __future__ import annotations

import functools
import multiprocessing
import os
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import networkx as nx

from agents.central import CentralPlanner
from agents.hub import Hub
from agents.policy import Policy
from agents.registry import make_policy
from comms.messages import Commit, HubStatus, Proposal
from comms.protocol import TurnSchedule
from world.config import SimulationConfig
from world.scenario import Scenario, depot_locations, package_box
from world.streams import EpisodeStreams
from world.tasks import generate_tasks
from world.world import EpisodeResult, World


class Bus:
    def __init__(self, graph: nx.DiGraph, hubs: dict[int, Hub]) -> None:
        self._observers = {h: [hubs[g] for g in sorted(graph.predecessors(h))] for h in graph.nodes}
        self.proposals: dict[int, Proposal] = {}  # the world's subscription: latest proposal per hub
        self.messages = 0

    def publish_status(self, status: HubStatus) -> None:
        self.messages += 1
        for hub in self._observers[status.hub]:
            hub.on_status(status)

    def publish_proposal(self, proposal: Proposal) -> None:
        self.messages += 1
        self.proposals[proposal.hub] = proposal
        for hub in self._observers[proposal.hub]:
            hub.on_proposal(proposal)


@dataclass(frozen=True)
class Episode:
    """Everything fixed before the first tick of one trial."""

    config: SimulationConfig
    scenario: Scenario
    world: World
    graph: nx.DiGraph
    schedule: TurnSchedule

    @classmethod
    def build(cls, config: SimulationConfig, trial: int) -> Episode:
        streams = EpisodeStreams.of(config.seed, trial)
        scenario = Scenario(depot_locations(config.depots), config.sensing_radius_km)
        tasks = generate_tasks(
            streams.tasks, package_box(config.depots, config.conflict), initial=config.initial_packages,
            p_new=config.p_new, window=config.window, arrivals_until=min(config.arrivals_until, config.horizon),
        )
        world = World(scenario, tasks, config.drones, streams.travel_key, config.spread)
        graph = config.comm_graph()
        return cls(config, scenario, world, graph, TurnSchedule(graph, streams.schedule_key))

    @functools.cached_property
    def policy(self) -> Policy:
        return make_policy(self.config)

    def hubs(self) -> dict[int, Hub]:
        return {
            h: Hub(h, self.scenario, self.graph, self.policy, self.schedule, self.config.planner)
            for h in sorted(self.graph.nodes)
        }


def run_episode(config: SimulationConfig, trial: int = 0) -> EpisodeResult:
    """One trial, each hub planning for itself from what the bus lets it hear (a policy that needs a
    global view, SCoBA, plans for the whole fleet as one planner instead)."""
    started = time.perf_counter()
    episode = Episode.build(config, trial)
    if episode.policy.global_view:
        return _run_planner(episode, started)
    world = episode.world
    hubs = episode.hubs()
    bus = Bus(episode.graph, hubs)
    max_rounds = next(iter(hubs.values())).policy.max_rounds
    step_times: list[float] = []
    rounds_used: list[int] = []
    for t in range(config.horizon):
        reports = world.begin_tick(t)
        for report in reports:
            bus.publish_status(hubs[report.hub].on_report(report))
        bus.proposals = {}
        planning = 0.0
        rounds = 0
        for r in range(1, max_rounds + 1):
            rounds = r
            changed = False
            for phase in episode.schedule.phases(t, r):
                proposals = []
                for h in phase:
                    start = time.perf_counter()
                    proposals.append(hubs[h].take_turn(t, r))
                    planning += time.perf_counter() - start
                for proposal in proposals:
                    bus.publish_proposal(proposal)
                    changed |= proposal.changed
            if not changed:
                break
        for h, proposal in sorted(bus.proposals.items()):
            world.dispatch(t, h, proposal.choices)
        commit = Commit(t=t, rounds=rounds)
        for hub in hubs.values():
            hub.on_commit(commit)
        if world.has_active_packages(t):
            step_times.append(planning)
            if any(r.idle for r in reports):
                rounds_used.append(rounds)
    result = world.finish(config.horizon)
    result.step_times = step_times
    result.rounds = rounds_used
    result.wall_time = time.perf_counter() - started
    return result


def run_centralized_episode(config: SimulationConfig, trial: int = 0) -> EpisodeResult:
    """The same trial under one planner that senses what any hub senses and decides for every drone:
    how global-view policies run, and the reference the decentralised hubs must reproduce."""
    return _run_planner(Episode.build(config, trial), time.perf_counter())


def _run_planner(episode: Episode, started: float) -> EpisodeResult:
    config = episode.config
    world = episode.world
    planner = CentralPlanner(episode.scenario, episode.policy, episode.schedule, config.planner, world.hub_of)
    step_times: list[float] = []
    rounds_used: list[int] = []
    for t in range(config.horizon):
        reports = world.begin_tick(t)
        start = time.perf_counter()
        dispatches, rounds = planner.plan(reports)
        planning = time.perf_counter() - start
        for h, choices in sorted(dispatches.items()):
            world.dispatch(t, h, choices)
        if world.has_active_packages(t):
            step_times.append(planning)
            if any(r.idle for r in reports):
                rounds_used.append(rounds)
    result = world.finish(config.horizon)
    result.step_times = step_times
    result.rounds = rounds_used
    result.wall_time = time.perf_counter() - started
    return result


def _run_one(args: tuple[SimulationConfig, int]) -> EpisodeResult:
    return run_episode(*args)


def run_trials(config: SimulationConfig, *, workers: int | None = None,
               progress: Callable[[int, int], None] | None = None) -> list[EpisodeResult]:
    """Trials 0..trials-1 of a configuration, spread over the cores; results in trial order."""
    jobs = [(config, trial) for trial in range(config.trials)]
    workers = min(workers or os.cpu_count() or 1, len(jobs))
    results: list[EpisodeResult] = []
    if workers <= 1:
        for job in jobs:
            results.append(_run_one(job))
            if progress:
                progress(len(results), len(jobs))
        return results
    # spawn, never fork: a parent that has a Zenoh session open must not fork.
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        for result in pool.map(_run_one, jobs, chunksize=max(1, len(jobs) // (8 * workers))):
            results.append(result)
            if progress:
                progress(len(results), len(jobs))
    return results
