"""The in-process transport: the world's clock (:func:`world.clock.run_world`) and the hubs in one
process, messages passed as objects, and trials spread over the cores.

Only what can change an outcome is done. A hub at rest (:meth:`agents.hub.Hub.at_rest`: it could not
plan at its last report, and the new one brings nothing new) is not handed its report; of the hubs
that took it, only those that can plan take turns (a tick at which none can takes no turn: its
planning time is 0), and only they hear statuses and proposals. A hub left out would have proposed
nothing in every round, and the world reads a missing proposal as an empty one; an empty proposal is
not delivered either, for the same reason (only a hub process waits for it:
:meth:`agents.hub.Hub.ready`), nor a status without idle drones. What is delivered skips the checks
a message from another process takes (:meth:`agents.hub.Hub.on_proposal`): the hubs here made it
from the world's reports. Hub processes on Zenoh take every message, with the same outcomes."""

from __future__ import annotations

import functools
import time
from collections.abc import Callable
from dataclasses import dataclass

import networkx as nx

from agents import setup
from agents.central import CentralPlanner
from agents.hub import Hub
from agents.policy import Policy, PolicyError
from agents.registry import make_policy
from agents.schedule import TurnSchedule
from comms.cluster import Executor, LocalPool
from world.clock import Transport, run_world
from world.comm_schedule import CommSchedule
from world.config import SimulationConfig
from world.messages import Commit, Proposal, TickReport
from world.results import EpisodeResult
from world.world import World


class HubsInProcess:
    """Transport: the hubs are objects here; a hub's status and proposals reach the hubs observing it
    and the world, nobody else (what the router's ACL does on Zenoh). Hubs of one phase compute their
    proposals before any of them is delivered, as separate processes would."""

    def __init__(self, graph: nx.DiGraph | CommSchedule, hubs: dict[int, Hub], schedule: TurnSchedule) -> None:
        self._hubs = hubs
        self._schedule = schedule
        self._comm = CommSchedule.of(graph)
        # per period of the graph schedule: who hears each hub
        self._by_period = [{h: [hubs[g] for g in sorted(self._comm.observers(h, k))] for h in self._comm.hubs}
                           for k in range(len(self._comm.periods))]
        self._observers = self._by_period[0]
        # ... and whom each hub hears
        self._heard_in = [{h: sorted(self._comm.observed(h, k)) for h in self._comm.hubs}
                          for k in range(len(self._comm.periods))]
        self._heard = self._heard_in[0]
        self._scheduled = self._comm.scheduled
        self._statuses = any(hub.policy.plans_for_peers for hub in hubs.values())
        self._planning: dict[int, Hub] = {}  # the hubs that took this tick's report and can plan: they alone
        # take turns, hear their peers and the commit

    def send_reports(self, reports: list[TickReport]) -> None:
        if self._scheduled:
            k = self._comm.period(reports[0].t)
            self._observers, self._heard = self._by_period[k], self._heard_in[k]
        hubs = self._hubs
        planning: dict[int, Hub] = {}
        for report in reports:
            hub = hubs[report.hub]
            if not hub.at_rest(report) and hub.take_report(report):
                planning[report.hub] = hub
        self._planning = planning
        if planning and self._statuses:
            self._deliver_statuses(reports)

    def _deliver_statuses(self, reports: list[TickReport]) -> None:
        """Each hub's status (its idle drones, hub at rest or not) to the hubs observing it that plan
        at this tick: the others never read it, nor does anyone read a status without idle drones."""
        statuses = [self._hubs[report.hub].status(report) for report in reports if report.idle]
        idle = {status.hub: status.idle for status in statuses if status is not None}
        if idle:
            t = reports[0].t
            for h, observer in self._planning.items():
                heard = {g: idle[g] for g in self._heard[h] if g in idle}
                if heard:
                    observer.hear_idle(t, heard)

    def proposals(self, t: int, r: int) -> dict[int, Proposal]:
        planning = self._planning
        heard = {}
        if len(planning) < 2:  # one hub: the order of turns does not matter
            for h, hub in planning.items():
                heard[h] = self._deliver(hub.take_turn(t, r))
            return heard
        for phase in self._schedule.phases(t, r):  # loops, no comprehensions: most phases are one hub
            made = []
            for h in phase:
                if h in planning:
                    made.append(planning[h].take_turn(t, r))
            for proposal in made:
                heard[proposal.hub] = self._deliver(proposal)
        return heard

    def _deliver(self, proposal: Proposal) -> Proposal:
        if proposal.choices:
            planning = self._planning
            for hub in self._observers[proposal.hub]:
                if hub.hub in planning:
                    hub.hear_proposal(proposal)
        return proposal

    def next_round(self, t: int, r: int) -> None:
        pass

    def commit(self, commit: Commit) -> None:
        for hub in self._planning.values():  # the others heard nothing of the tick to forget
            hub.on_commit(commit)

    def at_rest(self) -> bool:
        """Whether no hub can plan at this tick (its reports sent): its proposals are empty, and each
        hub is at rest at any later tick whose report brings nothing new (:meth:`agents.hub.Hub.at_rest`),
        so such ticks may pass without the hubs (:func:`world.clock.run_world`; :func:`run_episode` lets
        them, a subclass that must see every tick is run without)."""
        return not self._planning


class FleetInProcess(HubsInProcess):
    """Transport of a global-view policy: the hubs are objects here as above, but each forwards its
    report (what it senses, its idle drones) to the fleet planner and adopts the planner's decisions
    for its own drones, as the hub and planner processes do on Zenoh. The planner takes its rounds
    itself: its answer is final (one round of the world's)."""

    def __init__(self, graph: nx.DiGraph | CommSchedule, hubs: dict[int, Hub], schedule: TurnSchedule,
                 planner: CentralPlanner) -> None:
        super().__init__(graph, hubs, schedule)
        self._planner = planner
        self._sensed: list[TickReport] = []

    def send_reports(self, reports: list[TickReport]) -> None:
        super().send_reports(reports)
        self._sensed = sorted(reports, key=lambda report: report.hub)

    def at_rest(self) -> bool:
        return False  # the fleet planner plans at every tick, and its time is the step's

    def proposals(self, t: int, r: int) -> dict[int, Proposal]:
        return {p.hub: self._deliver(self._hubs[p.hub].adopt(t, p.choices)._replace(planning_s=p.planning_s))
                for p in self._planner.proposals(self._sensed)}


@dataclass(frozen=True)
class Episode:
    """Everything fixed before the first tick of one trial."""

    config: SimulationConfig
    trial: int
    world: World
    graph: CommSchedule
    schedule: TurnSchedule

    @classmethod
    def build(cls, config: SimulationConfig, trial: int) -> Episode:
        graph = config.comm_schedule()
        return cls(config, trial, setup.world(config, trial), graph, setup.schedule(config, graph, trial))

    @functools.cached_property
    def policy(self) -> Policy:
        return make_policy(self.config)

    @functools.cached_property
    def locations(self) -> list[tuple[float, float, int]]:
        """The packages' locations, as the scenario's travel rows are keyed."""
        return [(k.lat, k.lon, k.cell) for k in self.world.tasks]

    def hubs(self) -> dict[int, Hub]:
        # The hubs of this process share the scenario's travel rows, a pure function of a package's
        # location (the same bits as one by one: tests/agents/test_infoset.py): made for the episode's
        # packages in one call, not in a small call per tick as they are sensed. No hub learns anything
        # earlier by it.
        setup.scenario(self.config).travel_rows(self.locations, self.config.planner)
        return setup.hubs(self.config, self.trial, graph=self.graph, policy=self.policy, turns=self.schedule)

    def planner(self) -> CentralPlanner:
        return setup.planner(self.config, self.trial, policy=self.policy, turns=self.schedule)

    def transport(self) -> HubsInProcess:
        """Each hub planning for itself from what the graph lets it hear (under a policy that needs a
        global view, SCoBA, the hubs take the decisions of one fleet planner instead)."""
        if self.policy.global_view:
            return FleetInProcess(self.graph, self.hubs(), self.schedule, self.planner())
        return HubsInProcess(self.graph, self.hubs(), self.schedule)

    def run(self, transport: Transport, at_rest: Callable[[], bool] | None = None) -> EpisodeResult:
        """The trial over ``transport``; a fleet planner's answer is final (one round of the world's).
        ``at_rest``: :func:`world.clock.run_world`'s, given only by whoever knows the transport takes
        no tick that passes without it (:func:`run_episode`; one that records or checks every tick
        is run without)."""
        started = time.perf_counter()
        rounds = 1 if isinstance(transport, FleetInProcess) else self.policy.max_rounds
        result = run_world(self.world, transport, self.config.horizon, rounds,
                           welfare=setup.step_welfare(self.config, self.world), comm=self.graph, at_rest=at_rest)
        result.wall_time = time.perf_counter() - started
        where = setup.scenario(self.config)  # the trial's rows, which no later trial reads (a hub made
        # anew may read them again: they are made again, the same)
        for spread in {self.config.spread, self.config.planner}:
            where.forget_rows(self.locations, spread)
        return result


def run_episode(config: SimulationConfig, trial: int = 0) -> EpisodeResult:
    """One trial, each hub planning for itself (:meth:`Episode.transport`), the ticks at which no hub
    can plan and nothing new comes passed without the hubs (:meth:`HubsInProcess.at_rest`)."""
    episode = Episode.build(config, trial)
    transport = episode.transport()
    return episode.run(transport, at_rest=transport.at_rest)


def run_centralized_episode(config: SimulationConfig, trial: int = 0) -> EpisodeResult:
    """The same trial under one planner that senses what any hub senses and decides for every drone:
    the reference the decentralised hubs must reproduce."""
    episode = Episode.build(config, trial)
    return episode.run(FleetInProcess(episode.graph, episode.hubs(), episode.schedule, episode.planner()))


_WARMED: set[str] = set()  # the configurations whose policy this process has warmed


def run_timed(config: SimulationConfig, trial: int) -> EpisodeResult:
    """:func:`run_episode` as the commands run their trials: before a process's first trial of a
    configuration its policy is warmed (:func:`agents.setup.warm`), as a hub process is before it
    says it is ready, so that what a first large turn loads (SciPy's solver, a compiled kernel: most
    of a second) is not the planning time of a step of that trial. A policy that fails in the warming
    turn (as large as any turn can be) is judged by the trial's own turns, as a hub process's is."""
    key = config.model_dump_json()
    if key not in _WARMED:
        _WARMED.add(key)
        try:
            setup.warm(config, 1)
        except PolicyError:
            pass
    return run_episode(config, trial)


def _run_one(args: tuple[SimulationConfig, int]) -> EpisodeResult:
    return run_timed(*args)


def run_trials(config: SimulationConfig, *, workers: int | None = None, executor: Executor | None = None,
               progress: Callable[[int, int], None] | None = None) -> list[EpisodeResult]:
    """Trials 0..trials-1 of a configuration, spread over the cores (``workers`` processes) or over
    ``executor``'s; results in trial order."""
    jobs = [(config, trial) for trial in range(config.trials)]
    results: dict[int, EpisodeResult] = {}
    for done, (trial, result) in enumerate((executor or LocalPool(workers)).run(_run_one, jobs), 1):
        results[trial] = result
        if progress:
            progress(done, len(jobs))
    return [results[trial] for trial in range(len(jobs))]
