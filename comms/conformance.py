"""The conformance suite every policy passes: the built-in ones in the tests, anyone's with
``mrta check-policy package.module:Name``.

Each check takes the configuration to check the policy under (its ``policy`` names it) and returns
a short account of what it verified, or raises :class:`Failed` saying what went wrong (a
:class:`agents.policy.PolicyError` from the policy is a failure too). :data:`CHECKS` lists them in
the order they run; :func:`step_times` measures the policy's time per planning step beside IBR's on
the same seeds.
"""

from __future__ import annotations

import tempfile
import time
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agents import setup
from agents.policy import IDLE, HubView, Policy, PolicyError, protocol_problem, response_problem
from agents.registry import load_config, make_policy
from comms.local import Episode, HubsInProcess, run_centralized_episode, run_episode
from world.comm_schedule import CommSchedule
from world.config import SimulationConfig
from world.messages import Commit
from world.summary import summarize
from world.world import World

GRAPHS = ("complete", "ring", "empty")
DEPLOYED = dict(horizon=30, arrivals_until=20)  # a short deployed run


class Failed(AssertionError):
    """A check that the policy does not pass; the message says how."""


class NotApplicable(Exception):
    """A check that does not apply to this policy (it does not declare what the check tests)."""


def _random_view(rng: np.random.Generator, n: int, k: int, hubs: int = 1) -> HubView:
    """A view as a hub (or, with ``hubs`` > 1, the fleet planner) could build it: drones blocked by
    hub, one row of p and travel per hub, some packages out of a hub's reach (travel inf, p 0), every
    array read-only (a policy must not write into it)."""
    of = np.sort(rng.integers(1, hubs + 1, n))
    p_hub = rng.random((hubs, k)) * (rng.random((hubs, k)) < 0.8)
    travel_hub = np.where((p_hub == 0) & (rng.random((hubs, k)) < 0.5), np.inf, 1.0 + 30 * rng.random((hubs, k)))
    claims = rng.random(k) * (rng.random(k) < 0.3)
    starts = rng.random(k) * 20
    current = np.where(rng.random(n) < 0.3, rng.integers(0, max(k, 1), n), IDLE) if k else np.full(n, IDLE)
    view = HubView(t=int(rng.integers(0, 100)), drones=np.arange(n), hubs=of, tasks=np.arange(k) * 3, starts=starts,
                   deadlines=starts + 15 + rng.random(k) * 30, travel=travel_hub[of - 1], p=p_hub[of - 1],
                   current=current, claim_best=claims, claim_fail=1 - claims, pending_drones=np.zeros(0, dtype=int),
                   pending=np.zeros((0, k)))
    for a in view:
        if isinstance(a, np.ndarray):
            a.flags.writeable = False
    return view


def protocol(config: SimulationConfig, views: int = 200) -> str:
    """Its attributes have the protocol's types, and its answers to random views are valid, the same
    for the same view, and leave the view as it was."""
    policy = make_policy(config)
    why = protocol_problem(policy)
    if why is not None:
        raise Failed(why)
    rng = np.random.default_rng(0)
    for _ in range(views):
        view = _random_view(rng, int(rng.integers(0, 7)), int(rng.integers(0, 9)), 3 if policy.global_view else 1)
        x = policy.respond(view)
        why = response_problem(view, x)
        if why is not None:
            raise Failed(f"{why} (a random view of t={view.t})")
        if not np.array_equal(x, policy.respond(view)):
            raise Failed("two answers to the same view differ")
    return f"attributes typed, {views} random views answered validly and the same twice"


def deterministic(config: SimulationConfig) -> str:
    """An episode is a pure function of the seed."""
    config = config.model_copy(update={"graph": _graph(config, "ring")})
    a, b = run_episode(config, 2), run_episode(config, 2)
    if a.outcomes != b.outcomes or a.dispatches != b.dispatches:
        raise Failed(f"trial 2 of seed {config.seed} on {config.graph} ran twice gave different outcomes")
    return f"trial 2 of seed {config.seed} twice on {config.graph}: the same {a.dispatches} dispatches"


def _graph(config: SimulationConfig, graph: str) -> str:
    return "complete" if make_policy(config).global_view else graph


def legal_dispatches(config: SimulationConfig) -> str:
    """Only idle drones, each once, only toward packages its hub sensed, that it can reach, whose window
    is not over and that neither it nor a hub it observes attempted before (eq. (6))."""
    total = 0
    graphs = sorted({_graph(config, g) for g in GRAPHS}, key=GRAPHS.index)
    for graph in graphs:
        episode = Episode.build(config.model_copy(update={"graph": graph}), 0)
        world = episode.world
        attempted: dict[int, set[int]] = defaultdict(set)
        sent: dict[int, set[int]] = defaultdict(set)  # tick -> drones dispatched
        dispatch = world.dispatch

        def checked(t: int, hub: int, choices: tuple[tuple[int, int], ...], world: World = world,
                    attempted: dict[int, set[int]] = attempted, sent: dict[int, set[int]] = sent,
                    dispatch: Callable[[int, int, tuple[tuple[int, int], ...]], list[str]] = dispatch,
                    comm: CommSchedule = episode.graph, graph: str = graph) -> list[str]:
            seen = attempted[hub].union(*(attempted[g] for g in comm.observed(hub, comm.period(t))))
            for drone, task in choices:
                why = world.check_dispatch(hub, drone, task, t)
                if why is not None:
                    raise Failed(f"{graph} graph, t={t}: {why}")
                if drone in sent[t]:
                    raise Failed(f"{graph} graph, t={t}: drone {drone} dispatched twice")
                if world.tasks[task].deadline < t:
                    raise Failed(f"{graph} graph, t={t}: package {task}'s window is over")
                if task in seen:
                    raise Failed(f"{graph} graph, t={t}: hub {hub} sent drone {drone} to package {task}, "
                                 "attempted before by itself or a hub it observes")
                sent[t].add(drone)
            return dispatch(t, hub, choices)

        # this episode's world and transport only, wrapped in place (mypy forbids assigning to a method)
        world.dispatch = checked  # type: ignore[method-assign]
        transport = episode.transport()
        forward = transport.commit

        def committed(commit: Commit, world: World = world, attempted: dict[int, set[int]] = attempted,
                      forward: Callable[[Commit], None] = forward) -> None:
            # after the tick, so that the same tick's choices of other hubs are not in the past
            for drone, f in world.flights.items():
                if f.depart == commit.t:
                    attempted[world.hub_of[drone]].add(f.task)
            forward(commit)

        transport.commit = committed  # type: ignore[method-assign]
        result = episode.run(transport)
        if result.rejected:
            raise Failed(f"{graph} graph: the world refused {result.rejected} dispatch(es)")
        total += result.dispatches
    return f"{', '.join(graphs)}: {total} dispatches, all legal"


class _Asked:
    """A policy with its ``settles`` claim taken away: every hub turn asks it."""

    settles = False

    def __init__(self, policy: Policy) -> None:
        self._policy = policy

    def __getattr__(self, name: str) -> Any:
        return getattr(self._policy, name)


def settles(config: SimulationConfig, views: int = 200, trials: int = 2) -> str:
    """If it declares ``settles``: its answer to a random view, handed back as the current choices with
    the drones in a random order, is the same answer; and trials in which hubs keep a settled proposal
    give the outcomes, dispatches and rounds of trials in which every turn asks the policy (under the
    complete and ring graphs)."""
    policy = make_policy(config)
    if not getattr(policy, "settles", False):
        raise NotApplicable("it does not declare settles = True")
    if policy.global_view:
        raise NotApplicable("a global-view policy takes no hub turns")
    rng = np.random.default_rng(1)
    for _ in range(views):
        view = _random_view(rng, int(rng.integers(0, 7)), int(rng.integers(0, 9)))
        x = policy.respond(view)
        order = rng.permutation(len(x))
        again = view._replace(drones=view.drones[order], hubs=view.hubs[order], travel=view.travel[order],
                              p=view.p[order], current=x[order])
        for a in again:
            if isinstance(a, np.ndarray):
                a.flags.writeable = False
        y = policy.respond(again)
        if not np.array_equal(y, x[order]):
            raise Failed(f"its answer {x[order].tolist()} handed back (t={view.t}) gave {np.asarray(y).tolist()}")
    for graph in ("complete", "ring"):
        graphed = config.model_copy(update={"graph": graph})
        for trial in range(trials):
            episode = Episode.build(graphed, trial)
            asked = HubsInProcess(episode.graph, setup.hubs(graphed, trial, graph=episode.graph,
                                                            policy=_Asked(episode.policy), turns=episode.schedule),
                                  episode.schedule)
            every = episode.run(asked, at_rest=asked.at_rest)
            kept = run_episode(graphed, trial)
            if (every.outcomes, every.dispatches, every.rounds) != (kept.outcomes, kept.dispatches, kept.rounds):
                raise Failed(f"{graph} graph, trial {trial}: keeping settled proposals changed the outcome")
    return f"{views} answers handed back unchanged; {2 * trials} trials the same with every turn asked"


def deployed(config: SimulationConfig) -> str:
    """A short run over Zenoh (router, recorder, hub processes, world on loopback) gives the in-process
    outcome package by package, with the same dispatches and rounds."""
    from comms.deploy.deployment import Deployment

    config = config.model_copy(update=DEPLOYED | {"trials": 1})
    with tempfile.TemporaryDirectory(prefix="mrta-check-") as logs:
        with Deployment(config, logs=Path(logs), viz=False, round_timeout=20.0) as d:
            over_zenoh = d.results()[0].core()
    here = run_episode(config, 0)
    if over_zenoh.outcomes != here.outcomes:
        differ = sum(a != b for a, b in zip(over_zenoh.outcomes, here.outcomes))
        raise Failed(f"{differ} of {len(here.outcomes)} package outcome(s) differ over Zenoh")
    if (over_zenoh.dispatches, over_zenoh.rounds) != (here.dispatches, here.rounds):
        raise Failed("the dispatches or rounds per tick differ over Zenoh")
    return f"{config.horizon} ticks, {len(here.outcomes)} packages, {here.dispatches} dispatches: identical"


def centralised(config: SimulationConfig, trials: int = 2) -> str:
    """If it declares ``centralisable``: with every hub sensing every package under the complete
    graph, the hubs' turns give what one planner deciding for every drone gives."""
    policy = make_policy(config)
    if not getattr(policy, "centralisable", False):
        raise NotApplicable("it does not declare centralisable = True")
    if policy.global_view:
        raise NotApplicable("a global-view policy is one planner already")
    config = config.model_copy(update={"graph": "complete", "sensing_radius_km": 100.0})
    for trial in range(trials):
        a, b = run_episode(config, trial), run_centralized_episode(config, trial)
        if a.outcomes != b.outcomes or a.dispatches != b.dispatches:
            raise Failed(f"trial {trial}: the hubs' outcomes differ from the central planner's")
    return f"{trials} trials all-seeing under the complete graph: the central planner's outcomes"


@dataclass(frozen=True)
class Check:
    key: str
    title: str
    run: Callable[[SimulationConfig], str]
    deploys: bool = False


CHECKS = (
    Check("protocol", "protocol: attributes, valid and pure answers", protocol),
    Check("deterministic", "deterministic for a seed", deterministic),
    Check("legal", "only idle drones, once; sensed reachable available packages", legal_dispatches),
    Check("settles", "a settled answer is kept (if it declares settles)", settles),
    Check("deployed", "in-process = over Zenoh (short deployed run)", deployed, deploys=True),
    Check("centralised", "decentralised = centralised (all-seeing, complete)", centralised),
)


@dataclass(frozen=True)
class Result:
    check: Check
    passed: bool | None  # None: not applicable
    detail: str
    seconds: float


def run_check(check: Check, config: SimulationConfig) -> Result:
    started = time.perf_counter()
    try:
        detail, passed = check.run(config), True
    except NotApplicable as e:
        detail, passed = f"not applicable: {e}", None
    except (Failed, PolicyError) as e:
        detail, passed = str(e), False
    return Result(check, passed, detail, time.perf_counter() - started)


def step_times(config: SimulationConfig, trials: int) -> dict[str, dict[str, float]]:
    """The policy's and IBR's mean time per planning step and fraction late, in this process, on the
    same trials (seeds): a same-run ratio. One trial of each first, not counted (it fills the caches
    both share), then trial by trial, the two in alternating order."""
    ibr = load_config(None, **(config.model_dump(exclude={"policy"}) | {"policy": "ibr"}))
    configs = {"policy": config, "ibr": ibr}
    for c in configs.values():
        run_episode(c, 0)
    results: dict[str, list] = {"policy": [], "ibr": []}
    for trial in range(trials):
        for key in (("policy", "ibr") if trial % 2 == 0 else ("ibr", "policy")):
            results[key].append(run_episode(configs[key], trial))
    return {key: {k: summarize(r)[k] for k in ("step_time_mean_s", "frac_late_mean")} for key, r in results.items()}
