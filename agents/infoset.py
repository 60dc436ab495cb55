"""A hub's information set about packages: what it sensed, and which were attempted.

Holds the packages the hub sensed (K_it), forgets those attempted by itself or a hub it observes and
those whose window closed, and turns the rest (K'_it, eq. (6)) into the arrays a policy reads: success
probabilities p_hk(t) = F(deadline - t; mu_hk) for *every* hub h (a hub knows where the other hubs are,
so it can weigh their drones' claims on the packages it sees) and whether each package lies in each
hub's sensing region. ``absolute_deadline`` (a reference defect, for the policies that have it in the
reference code: Hungarian and SCoBA) evaluates p at the absolute deadline, F(deadline), instead.
"""

from __future__ import annotations

import operator
from collections.abc import Callable
from typing import Any, Generic, TypeVar

import numpy as np

from agents.ties import TieRule
from world.scenario import Scenario
from world.tasks import Task
from world.travel import Spread, prepared_cdf, prepared_success

_SCALAR_UP_TO = 24
_deadline = operator.itemgetter(1)  # of a package's row
T = TypeVar("T")


class lazy(Generic[T]):
    """``functools.cached_property`` without its lock (Python 3.11 takes one on every first read,
    which costs more than making a small array): these objects are read by one thread."""

    def __init__(self, make: Callable[[Any], T]) -> None:
        self._make = make
        self._name = make.__name__
        self.__doc__ = make.__doc__

    def __set_name__(self, owner: type, name: str) -> None:
        self._name = name

    def __get__(self, obj: Any, owner: type | None = None) -> T:
        if obj is None:
            return self  # type: ignore[return-value]
        value = obj.__dict__[self._name] = self._make(obj)
        return value


def read_only(a: np.ndarray) -> np.ndarray:
    """``a``, no longer writeable (arrays shared between turns or steps)."""
    a.setflags(write=False)  # half the cost of setting a.flags.writeable
    return a


class Packages:
    """The available packages in the tie rule's order of preference (by number under ``index``), with
    what does not depend on the time: kept from step to step while they stay the same (so read-only).
    Arrays are made when first read: a small hub's turn reads lists."""

    def __init__(self, ids: list[int], rows: list[tuple], n_hubs: int) -> None:
        self.ids = ids  # package numbers, in order
        self.rows = rows  # per package: (start, deadline, mu row, inverse half-width row, in range row)
        self._h = n_hubs
        self.deadline_list = list(map(_deadline, rows))
        self._travel: dict[tuple[int, int], np.ndarray] = {}
        self._columns: dict[tuple[int, int], np.ndarray] = {}

    @lazy
    def index(self) -> dict[int, int]:
        """Package number -> column."""
        return dict(zip(self.ids, range(len(self.ids))))

    @lazy
    def tasks(self) -> np.ndarray:
        return read_only(np.array(self.ids, dtype=int))

    @lazy
    def starts(self) -> np.ndarray:
        return read_only(np.array([r[0] for r in self.rows], dtype=float))

    @lazy
    def deadlines(self) -> np.ndarray:
        return read_only(np.array(self.deadline_list, dtype=float))

    def _matrix(self, field: int, dtype) -> np.ndarray:
        return read_only(np.array([r[field] for r in self.rows], dtype=dtype).reshape(-1, self._h))

    @lazy
    def mu(self) -> np.ndarray:
        return self._matrix(2, float)

    @lazy
    def inv(self) -> np.ndarray:
        return self._matrix(3, float)

    @lazy
    def in_range(self) -> np.ndarray:
        return self._matrix(4, bool)

    def column(self, field: int, h: int) -> np.ndarray:
        """(K,) read-only: column h of :attr:`mu` (field 2) or :attr:`inv` (field 3), made alone (a
        hub reads its own column; the whole matrix costs as many numbers as there are hubs)."""
        column = self._columns.get((field, h))
        if column is None:
            column = self._columns[(field, h)] = read_only(np.array([r[field][h] for r in self.rows], dtype=float))
        return column

    def travel(self, h: int, n: int) -> np.ndarray:
        """(n, K) read-only: n rows of column h of :attr:`mu` (what does not change while the packages
        stay the same is made once for all the turns that read it)."""
        rows = self._travel.get((h, n))
        if rows is None:
            column = self.column(2, h)[None, :]
            rows = self._travel[(h, n)] = read_only(np.repeat(column, n, axis=0)) if n > 1 else column
        return rows


class Columns:
    """The available packages at one step (:class:`Packages`) and their success probabilities, per hub
    or all at once, as arrays or lists, computed when first read."""

    def __init__(self, now: float, packages: Packages) -> None:
        self.now = now  # p = F(deadline - now)
        self.packages = packages
        self.ids = packages.ids
        self.deadline_list = packages.deadline_list
        self._rows = packages.rows
        self._columns: dict[int, np.ndarray] = {}
        self._lists: dict[int, list[float]] = {}
        self._weighed: dict[int, list[float]] = {}
        self._at: dict[tuple[int, int], float] = {}

    @lazy
    def index(self) -> dict[int, int]:
        """Package number -> column."""
        return self.packages.index

    @lazy
    def tasks(self) -> np.ndarray:
        """(K,) package numbers."""
        return self.packages.tasks

    @lazy
    def starts(self) -> np.ndarray:
        """(K,) window starts."""
        return self.packages.starts

    @lazy
    def deadlines(self) -> np.ndarray:
        """(K,) window ends."""
        return self.packages.deadlines

    @lazy
    def mu(self) -> np.ndarray:
        """(K, H) mean travel time from each hub, minutes (inf: unreachable)."""
        return self.packages.mu

    @lazy
    def _inv(self) -> np.ndarray:
        return self.packages.inv

    @lazy
    def in_range(self) -> np.ndarray:
        """(K, H) whether each hub senses each package."""
        return self.packages.in_range

    @lazy
    def p(self) -> np.ndarray:
        """(K, H) success probability of a drone of each hub."""
        return prepared_cdf(self.deadlines[:, None] - self.now, self.mu, self._inv)

    def travel(self, h: int, n: int) -> np.ndarray:
        """(n, K) n rows of column h of :attr:`mu`."""
        return self.packages.travel(h, n)

    def p_of(self, h: int) -> np.ndarray:
        """(K,) success probability of a drone of hub index h (0-based): column h of :attr:`p`."""
        column = self._columns.get(h)
        if column is None:
            if "p" in self.__dict__:  # all columns are there already
                column = self.p[:, h]
            elif len(self.ids) <= _SCALAR_UP_TO:  # a few numbers: cheaper one by one than by numpy calls
                column = np.array(self.p_list(h), dtype=float)
            else:
                packages = self.packages
                column = prepared_cdf(self.deadlines - self.now, packages.column(2, h), packages.column(3, h))
            self._columns[h] = column
        return column

    def p_list(self, h: int) -> list[float]:
        """:meth:`p_of` as a list (not to be written into)."""
        row = self._lists.get(h)
        if row is None:
            if "p" in self.__dict__ or h in self._columns:
                row = self.p_of(h).tolist()
            else:  # one by one at any size: cheaper than the column's arrays made for one turn's list
                t = self.now  # prepared_success's operations in line (a call per package costs as much again)
                row = [0.5 + z * (0.75 - 0.25 * z * z) for r in self._rows for z in [(r[1] - t - r[2][h]) * r[3][h]]
                       for z in [-1.0 if z < -1.0 else 1.0 if z > 1.0 else z]]
            self._lists[h] = row
        return row

    def weighed_list(self, h: int) -> list[float]:
        """The success probability of a drone of hub index h, 0 where that hub does not sense the
        package, as a list (not to be written into)."""
        row = self._weighed.get(h)
        if row is None:
            if "p" in self.__dict__ or h in self._lists or h in self._columns:
                row = [p if r[4][h] else 0.0 for p, r in zip(self.p_list(h), self._rows)]
            else:  # only the packages that hub senses (most of a peer's are not)
                t = self.now
                row = [prepared_success(r[1] - t, r[2][h], r[3][h]) if r[4][h] else 0.0 for r in self._rows]
            self._weighed[h] = row
        return row

    def weighed(self, hubs: list[int]) -> np.ndarray:
        """(len(hubs), K) the success probability of a drone of each hub index (0-based), 0 where that
        hub does not sense the package."""
        place = {h: i for i, h in enumerate(dict.fromkeys(hubs))}  # one row per hub, copied per drone
        if "p" in self.__dict__ or len(place) * len(self.ids) > _SCALAR_UP_TO:
            return (self.p[:, hubs] * self.in_range[:, hubs]).T
        table = np.array([self.weighed_list(h) for h in place], dtype=float).reshape(len(place), len(self.ids))
        return table[[place[h] for h in hubs]]

    def p_at(self, c: int, h: int) -> float:
        """Entry (c, h) of :attr:`p` (remembered: a hub's later rounds read its peers' choices again)."""
        p = self._at.get((c, h))
        if p is None:
            if "p" in self.__dict__:
                p = float(self.p[c, h])
            else:
                r = self._rows[c]
                p = prepared_success(r[1] - self.now, r[2][h], r[3][h])
            self._at[(c, h)] = p
        return p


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
        self._sorted: Packages | None = None  # the rows by package number, until they change
        self._earliest = np.inf  # the earliest deadline known
        self.attempted: set[int] = set()

    def add(self, tasks: tuple[Task, ...] | list[Task]) -> None:
        rows, attempted = self._rows, self.attempted
        table = self._scenario.travel_table(self._spread)
        for k in tasks:  # a loop, no comprehension: most reports bring one package, already in the table
            if k.id in rows or k.id in attempted:
                continue
            travel = table.get((k.lat, k.lon, k.cell))
            if travel is None:  # not made in this process yet: those of every package of the report at once
                self._scenario.travel_rows([(j.lat, j.lon, j.cell) for j in tasks], self._spread)
                travel = table[k.lat, k.lon, k.cell]
            mu, inv, in_range = travel
            rows[k.id] = (k.start, k.deadline, mu, inv, in_range)
            if k.deadline < self._earliest:
                self._earliest = k.deadline
            self._sorted = None

    @property
    def empty(self) -> bool:
        """No package known (open or not): nothing to plan, whatever the step."""
        return not self._rows

    def holds_any(self, tasks) -> bool:
        """Whether some of these packages is known and not attempted."""
        return not self._rows.keys().isdisjoint(tasks)

    def mark_attempted(self, tasks) -> None:
        if not tasks:
            return
        self.attempted.update(tasks)
        rows = self._rows
        for k in tasks:
            if rows.pop(k, None) is not None:
                self._sorted = None

    def available(self, t: int) -> bool:
        """Whether some known package is still open at t (forgetting those that are not)."""
        rows = self._rows
        if self._earliest < t:
            for k in [k for k, row in rows.items() if row[1] < t]:
                del rows[k]
            self._earliest = min((row[1] for row in rows.values()), default=np.inf)
            self._sorted = None
        return bool(rows)

    def columns(self, t: int) -> Columns:
        self.available(t)
        if self._sorted is None:
            ids = sorted(self._rows)
            self._sorted = Packages(ids, list(map(self._rows.__getitem__, ids)), self._scenario.n_hubs)
        packages = self._sorted
        order = self._ties.order(t, packages.ids, packages.deadline_list)
        if order is not None:
            packages = Packages([packages.ids[i] for i in order], [packages.rows[i] for i in order],
                                self._scenario.n_hubs)
        # p is evaluated at `now`: the current tick, or 0 for the reference's absolute deadline
        return Columns(0 if self._absolute else t, packages)
