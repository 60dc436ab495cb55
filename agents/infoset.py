"""A hub's information set about packages: what it sensed, and which were attempted.

Holds the packages the hub sensed (K_it), forgets those attempted by itself or a hub it observes and
those whose window closed, and turns the rest (K'_it, eq. (6)) into the arrays a policy reads: success
probabilities p_hk(t) = F(deadline - t; mu_hk) for *every* hub h (a hub knows where the other hubs are,
so it can weigh their drones' claims on the packages it sees) and whether each package lies in each
hub's sensing region. ``absolute_deadline`` (a reference defect, for the policies that have it in the
reference code: Hungarian and SCoBA) evaluates p at the absolute deadline, F(deadline), instead.
"""

from __future__ import annotations

import functools

import numpy as np

from agents.ties import TieRule
from world.scenario import Scenario
from world.tasks import Task
from world.travel import Spread, prepared_cdf, prepared_success

_SCALAR_UP_TO = 24


class Columns:
    """The available packages at one step, in the tie rule's order of preference (by number under
    ``index``). Success probabilities are computed when first read, per hub or all at once."""

    def __init__(self, now: float, tasks: np.ndarray, starts: np.ndarray, deadlines: np.ndarray, mu: np.ndarray,
                 inv: np.ndarray, in_range: np.ndarray) -> None:
        self.now = now  # p = F(deadline - now)
        self.tasks = tasks  # (K,)
        self.starts = starts  # (K,) window starts
        self.deadlines = deadlines  # (K,)
        self.mu = mu  # (K, H) mean travel time from each hub, minutes (inf: unreachable)
        self.in_range = in_range  # (K, H)
        self.index = dict(zip(tasks.tolist(), range(len(tasks))))  # package number -> column
        self._inv = inv
        self._columns: dict[int, np.ndarray] = {}

    @functools.cached_property
    def p(self) -> np.ndarray:
        """(K, H) success probability of a drone of each hub."""
        return prepared_cdf(self.deadlines[:, None] - self.now, self.mu, self._inv)

    def p_of(self, h: int) -> np.ndarray:
        """(K,) success probability of a drone of hub index h (0-based): column h of :attr:`p`."""
        column = self._columns.get(h)
        if column is None:
            if "p" in self.__dict__:  # all columns are there already
                column = self.p[:, h]
            elif len(self.tasks) <= _SCALAR_UP_TO:  # a few numbers: cheaper one by one than by numpy calls
                t = self.now
                column = np.array([prepared_success(d - t, mu, inv) for d, mu, inv in
                                   zip(self.deadlines.tolist(), self.mu[:, h].tolist(), self._inv[:, h].tolist())])
            else:
                column = prepared_cdf(self.deadlines - self.now, self.mu[:, h], self._inv[:, h])
            self._columns[h] = column
        return column

    def p_at(self, c: int, h: int) -> float:
        """Entry (c, h) of :attr:`p`."""
        if "p" in self.__dict__:
            return float(self.p[c, h])
        return prepared_success(float(self.deadlines[c]) - self.now, float(self.mu[c, h]), float(self._inv[c, h]))


class TaskBook:
    """Known, unattempted packages: one row per package, turned into arrays (by package number) when
    a step reads them."""

    def __init__(self, scenario: Scenario, spread: Spread, ties: TieRule = TieRule(),
                 absolute_deadline: bool = False) -> None:
        self._scenario = scenario
        self._absolute = absolute_deadline
        self._spread = spread
        self._ties = ties
        self._rows: dict[int, tuple] = {}  # package -> (start, deadline, mu row, inverse half-width row, in range row)
        self._arrays: tuple[np.ndarray, ...] | None = None  # the rows as arrays, until they change
        self._earliest = np.inf  # the earliest deadline known
        self.attempted: set[int] = set()

    def add(self, tasks: tuple[Task, ...] | list[Task]) -> None:
        if not tasks:
            return
        rows, attempted = self._rows, self.attempted
        fresh = [k for k in tasks if k.id not in rows and k.id not in attempted]
        if not fresh:
            return
        travel = self._scenario.travel_rows([(k.lat, k.lon, k.cell) for k in fresh], self._spread)
        for k, (mu, inv, in_range) in zip(fresh, travel):
            rows[k.id] = (k.start, k.deadline, mu, inv, in_range)
            if k.deadline < self._earliest:
                self._earliest = k.deadline
        self._arrays = None

    @property
    def empty(self) -> bool:
        """No package known (open or not): nothing to plan, whatever the step."""
        return not self._rows

    def mark_attempted(self, tasks) -> None:
        if not tasks:
            return
        self.attempted.update(tasks)
        rows = self._rows
        for k in tasks:
            if rows.pop(k, None) is not None:
                self._arrays = None

    def available(self, t: int) -> bool:
        """Whether some known package is still open at t (forgetting those that are not)."""
        rows = self._rows
        if self._earliest < t:
            for k in [k for k, row in rows.items() if row[1] < t]:
                del rows[k]
            self._earliest = min((row[1] for row in rows.values()), default=np.inf)
            self._arrays = None
        return bool(rows)

    def columns(self, t: int) -> Columns:
        self.available(t)
        rows = self._rows
        if self._arrays is None:
            numbers = sorted(rows)
            h = self._scenario.n_hubs
            chosen = [rows[k] for k in numbers]
            self._arrays = (np.array(numbers, dtype=int), np.array([r[0] for r in chosen], dtype=float),
                            np.array([r[1] for r in chosen], dtype=float),
                            np.array([r[2] for r in chosen], dtype=float).reshape(-1, h),
                            np.array([r[3] for r in chosen], dtype=float).reshape(-1, h),
                            np.array([r[4] for r in chosen], dtype=bool).reshape(-1, h))
        ids, start, deadline, mu, inv, in_range = self._arrays
        order = self._ties.order(t, ids, deadline)
        if order is not None:
            ids, start, deadline, mu, inv, in_range = (a[order] for a in (ids, start, deadline, mu, inv, in_range))
        # p is evaluated at `now`: the current tick, or 0 for the reference's absolute deadline
        return Columns(0 if self._absolute else t, ids, start, deadline, mu, inv, in_range)
