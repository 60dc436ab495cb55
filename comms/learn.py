"""A PettingZoo ``ParallelEnv`` over the same world, hubs and clock as ``mrta simulate``, for learning
policies (the ``learn`` extra).

Agents are the hubs (``hub1`` .. ``hubH``; ``learners`` may keep some of them as the configured
policy, run inside the environment). One environment step is **one learning hub's turn**: the turn
protocol of :mod:`agents.schedule` is kept as it is (per tick, rounds of turns in a random hub order,
each turn reading the observed hubs' proposals that came before it; a new round while some proposal
changed, up to ``rounds``), and a turn of a hub that has nothing to decide (no idle drone, or no
available package) takes no step. So the episode runs literally the code ``mrta simulate`` runs
(:func:`world.clock.run_world` with the in-process transport): the environment answers a learning
hub's turn with the action it is given. Feeding IBR's answer to each observation reproduces
``mrta simulate --policy ibr`` package by package (tested). The episode runs on a worker thread that
waits, at each learning hub's turn, for :meth:`HubsEnv.step`; nothing else runs meanwhile, so the
outcome does not depend on timing.

Observation (a ``Dict``; fixed sizes: ``D`` = the most drones a hub has, ``K`` = ``max_packages``):
the acting hub's view of its turn (its information set, :class:`agents.policy.HubView`) with columns
in the tie rule's order, padded: ``valid`` (K) a column holds a package; ``p`` (K) its drones'
success probability p_ik(t); ``opens_in``, ``closes_in`` (K) the window, minutes from now;
``travel`` (K) mean flight time (0 where unreachable) and ``reachable`` (K); ``claim_best`` and
``claim_fail`` (K) the observed hubs' choices this tick (the best p among their drones choosing the
package, and the product of their failure probabilities); ``idle`` (D) which rows are idle drones,
in the order they decide; ``current`` (D) their choices from this tick's earlier rounds (action
codes); ``turn`` (1) whether this observation is a turn; ``t`` (1); ``action_mask``: per drone row, which
codes are allowed. Every other agent gets the same keys blank (``turn`` 0, only code 0 allowed).
Beyond K available packages the rest are not shown (``info["hidden"]`` counts them).

Action: ``MultiDiscrete([K + 1] * D)``, one code per row: 0 stays idle, c + 1 sends the drone to
column c. A code the mask forbids is taken as 0 (counted in ``info["refused"]`` on the next step),
or with ``strict=True`` raises :class:`agents.policy.PolicyError`.

Reward: each hub's packages delivered in time (its drones' first arrivals within the window,
completed by the horizon), when the world resolves the arrival; the sum over an episode is the
episode's ``delivered``. ``reset(seed=s)`` starts trial 0 of seed s (the seed of ``mrta simulate
--seed s``); ``reset()`` the next trial of the same seed. ``options`` are not used.
"""

from __future__ import annotations

import functools
import queue
import threading
from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from agents import setup
from agents.policy import IDLE, HubView, PolicyError
from agents.registry import load_config, make_policy, spec
from comms.local import Episode, HubsInProcess
from world.clock import run_world
from world.config import ConfigError, SimulationConfig
from world.messages import ArrivalOutcome, TickReport
from world.results import EpisodeResult
from world.world import drone_hubs

_STOP = object()  # sent to the worker: the episode is abandoned (reset or close)


class _Abandoned(Exception):
    pass


@dataclass(frozen=True)
class _Learner:
    """A learning hub's policy: its answer is the action the environment is given for its turn."""

    env: HubsEnv
    hub: int
    max_rounds: int
    plans_for_peers: bool
    name: str = "learner"
    global_view: bool = False

    def respond(self, view: HubView) -> np.ndarray:
        return self.env._turn(self.hub, view)


class _Crediting(HubsInProcess):
    """The in-process transport, crediting each hub with its drones' deliveries as they are reported."""

    def __init__(self, episode: Episode, hubs, credit) -> None:
        super().__init__(episode.graph, hubs, episode.schedule)
        self._world = episode.world
        self._horizon = episode.config.horizon
        self._credit = credit

    def send_reports(self, reports: list[TickReport]) -> None:
        tasks = self._world.tasks
        for report in reports:
            for a in report.arrivals:
                if a.outcome is ArrivalOutcome.DELIVERED and max(a.time, tasks[a.task].start) <= self._horizon:
                    self._credit(report.hub, 1.0)
        super().send_reports(reports)


class HubsEnv(ParallelEnv):
    metadata = {"name": "mrta_hubs_v0", "render_modes": [], "is_parallelizable": True}

    def __init__(self, config: SimulationConfig | None = None, *, learners: list[int] | None = None,
                 max_packages: int = 64, rounds: int | None = None, strict: bool = False) -> None:
        self.config = config if config is not None else load_config()
        hubs = sorted(self.config.comm_graph().nodes)
        self.learners = sorted(hubs if learners is None else learners)
        if not set(self.learners) <= set(hubs) or not self.learners:
            raise ConfigError(f"learners must be some of the hubs 1..{len(hubs)}, not {learners}")
        if max_packages < 1 or (rounds is not None and rounds < 1):
            raise ConfigError("max_packages and rounds must be at least 1")
        own = spec(self.config.policy)
        if set(hubs) - set(self.learners) and own.global_view:
            raise ConfigError(f"{self.config.policy} plans for the whole fleet"
                              f": it cannot run the hubs that do not learn")
        self.rounds = rounds if rounds is not None else make_policy(self.config).max_rounds
        self._plans_for_peers = own.policy.plans_for_peers
        self.strict = strict
        self._k = max_packages
        self._d = -(-self.config.drones // self.config.depots)
        self.possible_agents = [f"hub{h}" for h in self.learners]
        self.agents: list[str] = []
        self._seed, self._trial = self.config.seed, -1
        self._worker: threading.Thread | None = None
        self.result: EpisodeResult | None = None

    @functools.cache  # noqa: B019 (PettingZoo: the same space object on every call; it lives as long as the env)
    def observation_space(self, agent: str) -> spaces.Dict:
        k, d, horizon = self._k, self._d, float(self.config.horizon)
        times = spaces.Box(-np.inf, np.inf, (k,), np.float64)
        unit = spaces.Box(0.0, 1.0, (k,), np.float64)
        return spaces.Dict({
            "t": spaces.Box(0.0, horizon, (1,), np.float64),
            "turn": spaces.MultiBinary(1),
            "valid": spaces.MultiBinary(k),
            "p": unit,
            "opens_in": times,
            "closes_in": times,
            "travel": spaces.Box(0.0, np.inf, (k,), np.float64),
            "reachable": spaces.MultiBinary(k),
            "claim_best": unit,
            "claim_fail": unit,
            "idle": spaces.MultiBinary(d),
            "current": spaces.MultiDiscrete([k + 1] * d),
            "action_mask": spaces.Tuple([spaces.MultiBinary(k + 1) for _ in range(d)]),
        })

    @functools.cache  # noqa: B019 (as observation_space)
    def action_space(self, agent: str) -> spaces.MultiDiscrete:
        return spaces.MultiDiscrete([self._k + 1] * self._d)

    # -- the worker: the episode, as mrta simulate runs it ---------------------------------------
    def _run(self, config: SimulationConfig, trial: int) -> None:
        try:
            episode = Episode.build(config, trial)
            hubs = {h: setup.hub(config, trial, h, graph=episode.graph, turns=episode.schedule,
                                 policy=_Learner(self, h, self.rounds, self._plans_for_peers) if h in self.learners
                                 else episode.policy) for h in episode.graph.hubs}
            result = run_world(episode.world, _Crediting(episode, hubs, self._credit), config.horizon, self.rounds)
            self._to_env.put(("done", result))
        except _Abandoned:
            pass
        except BaseException as e:  # to the caller of step, in its thread
            self._to_env.put(("error", e))

    def _credit(self, hub: int, value: float) -> None:
        if hub in self._rewards:
            self._rewards[hub] += value
            self._credited[hub] += value

    def _turn(self, hub: int, view: HubView) -> np.ndarray:
        self._to_env.put(("turn", hub, view))
        x = self._to_worker.get()
        if x is _STOP:
            raise _Abandoned
        return x

    def _stop_worker(self) -> None:
        if self._worker is not None and self._worker.is_alive():
            self._to_worker.put(_STOP)
            self._worker.join()
        self._worker = None

    def _next(self) -> None:
        """Wait for the worker's next learning turn, or the episode's end."""
        message = self._to_env.get()
        if message[0] == "error":
            self._worker = None
            raise message[1]
        if message[0] == "done":
            self._asking, self.result = None, message[1]
        else:
            self._asking = message[1:]

    # -- observations ------------------------------------------------------------------------------
    def _blank(self, t: int) -> dict[str, Any]:
        k, d = self._k, self._d
        none = np.zeros(k + 1, dtype=np.int8)
        none[0] = 1
        return {"t": np.array([float(t)]), "turn": np.zeros(1, dtype=np.int8), "valid": np.zeros(k, dtype=np.int8),
                "p": np.zeros(k), "opens_in": np.zeros(k), "closes_in": np.zeros(k), "travel": np.zeros(k),
                "reachable": np.zeros(k, dtype=np.int8), "claim_best": np.zeros(k), "claim_fail": np.ones(k),
                "idle": np.zeros(d, dtype=np.int8), "current": np.zeros(d, dtype=np.int64),
                "action_mask": tuple(none.copy() for _ in range(d))}

    def _observe(self, view: HubView) -> dict[str, Any]:
        obs = self._blank(view.t)
        k, n = min(len(view.tasks), self._k), len(view.drones)
        travel = view.travel[0, :k]
        reachable = np.isfinite(travel)
        obs["turn"][0] = 1
        obs["valid"][:k] = 1
        obs["p"][:k] = view.p[0, :k]
        obs["opens_in"][:k] = view.starts[:k] - view.t
        obs["closes_in"][:k] = view.deadlines[:k] - view.t
        obs["travel"][:k] = np.where(reachable, travel, 0.0)
        obs["reachable"][:k] = reachable
        obs["claim_best"][:k] = view.claim_best[:k]
        obs["claim_fail"][:k] = view.claim_fail[:k]
        obs["idle"][:n] = 1
        current = view.current
        obs["current"][:n] = np.where((current != IDLE) & (current < k), current + 1, 0)
        for row in obs["action_mask"][:n]:
            row[1:k + 1] = reachable
        return obs

    def _observations(self) -> tuple[dict[str, Any], dict[str, dict]]:
        t = self._asking[1].t if self._asking else self.config.horizon
        obs = {a: self._blank(t) for a in self.agents}
        infos: dict[str, dict] = {a: {} for a in self.agents}
        if self._asking:
            hub, view = self._asking
            obs[f"hub{hub}"] = self._observe(view)
            infos[f"hub{hub}"] = {"t": view.t, "hidden": max(0, len(view.tasks) - self._k), "refused": self._refused}
        return obs, infos

    # -- the API -----------------------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None):
        self._stop_worker()
        if seed is not None:
            self._seed, self._trial = seed, 0
        else:
            self._trial += 1
        config = type(self.config).model_validate(self.config.model_dump() | {"seed": self._seed})
        self.agents = list(self.possible_agents)
        self._rewards = dict.fromkeys(self.learners, 0.0)  # since the last step
        self._credited = dict.fromkeys(self.learners, 0.0)  # this episode
        self._refused = 0
        self.result = None
        self._to_env: queue.Queue = queue.Queue()
        self._to_worker: queue.Queue = queue.Queue()
        self._worker = threading.Thread(target=self._run, args=(config, self._trial), daemon=True,
                                        name=f"mrta-episode-{self._seed}-{self._trial}")
        self._worker.start()
        self._next()
        return self._observations()

    def step(self, actions: dict[str, Any]):
        if not self.agents:
            raise RuntimeError("the episode is over: reset() first")
        self._refused = 0
        if self._asking is not None:
            hub, view = self._asking
            agent = f"hub{hub}"
            if agent not in actions:
                raise KeyError(f"step needs {agent}'s action: it is its turn")
            self._to_worker.put(self._choices(agent, view, actions[agent]))
            self._next()
        done = self._asking is None
        if done:
            for hub, delivered in self._delivered().items():
                self._rewards[hub] += delivered - self._credited[hub]
        rewards = {a: self._rewards[int(a[3:])] for a in self.agents}
        self._rewards = dict.fromkeys(self.learners, 0.0)
        obs, infos = self._observations()
        flags = dict.fromkeys(self.agents, done)
        truncated = dict.fromkeys(self.agents, False)
        if done:
            self.agents = []
            self._worker = None
        return obs, rewards, flags, truncated, infos

    def _choices(self, agent: str, view: HubView, action: Any) -> np.ndarray:
        """The action's codes as the policy's answer (columns or IDLE) for the view's drones."""
        codes = np.asarray(action, dtype=np.int64).reshape(-1)
        if codes.shape != (self._d,):
            raise PolicyError(f"{agent}: an action has {self._d} codes, not {codes.size}")
        n, k = len(view.drones), min(len(view.tasks), self._k)
        reachable = np.isfinite(view.travel[0, :k])
        x = np.full(n, IDLE)
        for i, code in enumerate(codes[:n].tolist()):
            if code == 0:
                continue
            if 1 <= code <= k and reachable[code - 1]:
                x[i] = code - 1
            elif self.strict:
                raise PolicyError(f"{agent}: at t={view.t} code {code} for drone {int(view.drones[i])} is not allowed")
            else:
                self._refused += 1
        return x

    def _delivered(self) -> dict[int, float]:
        """What each learning hub's drones delivered in the episode (the world's final account)."""
        hub_of = drone_hubs(self.config.drones, self.config.depots)
        if self.result is None:
            raise RuntimeError("the episode is not over")
        by_hub = dict.fromkeys(self.learners, 0.0)
        for o in self.result.outcomes:
            if o.delivered and hub_of[o.drone] in by_hub:
                by_hub[hub_of[o.drone]] += 1.0
        return by_hub

    def close(self) -> None:
        self._stop_worker()
