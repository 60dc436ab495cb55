"""A hub's information set about packages: what it sensed, and which were attempted.

Holds the packages the hub sensed (K_it), forgets those attempted by itself or a hub it observes and
those whose window closed, and turns the rest (K'_it, eq. (6)) into the arrays a policy reads: success
probabilities p_hk(t) = F(deadline - t; mu_hk) for *every* hub h (a hub knows where the other hubs are,
so it can weigh their drones' claims on the packages it sees) and whether each package lies in each
hub's sensing region.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from world.scenario import Scenario
from world.tasks import Task
from world.travel import Spread, cdf


@dataclass(frozen=True)
class Columns:
    """The available packages at one step, sorted by number."""

    tasks: np.ndarray  # (K,)
    deadlines: np.ndarray  # (K,)
    p: np.ndarray  # (K, H) success probability of a drone of each hub
    in_range: np.ndarray  # (K, H)
    index: dict[int, int]  # package number -> column


class TaskBook:
    def __init__(self, scenario: Scenario, spread: Spread) -> None:
        self._scenario = scenario
        self._spread = spread
        self._deadline: dict[int, float] = {}
        self._mu: dict[int, np.ndarray] = {}
        self._in_range: dict[int, np.ndarray] = {}
        self.attempted: set[int] = set()

    def add(self, tasks: tuple[Task, ...] | list[Task]) -> None:
        fresh = [k for k in tasks if k.id not in self._deadline and k.id not in self.attempted]
        if not fresh:
            return
        mu, in_range = self._scenario.mean_travel([k.lat for k in fresh], [k.lon for k in fresh])
        for row, k in enumerate(fresh):
            self._deadline[k.id] = k.deadline
            self._mu[k.id] = mu[row]
            self._in_range[k.id] = in_range[row]

    def mark_attempted(self, task: int) -> None:
        self.attempted.add(task)
        self._forget(task)

    def _forget(self, task: int) -> None:
        self._deadline.pop(task, None)
        self._mu.pop(task, None)
        self._in_range.pop(task, None)

    def columns(self, t: int) -> Columns:
        for k in [k for k, d in self._deadline.items() if d < t]:
            self._forget(k)
        ids = sorted(self._deadline)
        n_hubs = self._scenario.n_hubs
        if not ids:
            empty = np.zeros((0, n_hubs))
            return Columns(np.zeros(0, int), np.zeros(0), empty, empty.astype(bool), {})
        deadlines = np.array([self._deadline[k] for k in ids])
        mu = np.array([self._mu[k] for k in ids])
        p = cdf(deadlines[:, None] - t, mu, self._spread)
        in_range = np.array([self._in_range[k] for k in ids])
        return Columns(np.array(ids), deadlines, p, in_range, {k: c for c, k in enumerate(ids)})
