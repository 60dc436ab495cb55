"""The Hungarian baseline: a maximum-weight assignment of idle drones to packages, weight = success
probability p_ik(t) = F(deadline - t) (the current time, eq. (2); the references use the absolute
deadline, offered as the switch ``absolute_deadline_p``: the hub's task book then gives F(deadline)).
Only pairs with p > 0 are dispatched.

The paper defines it centrally. Its decentralised form here: at its turn, a hub solves the assignment
over its own idle drones *and* the idle drones of the hubs it observes that have not proposed yet
this tick (they are still free; their weights are their own p, 0 outside their hub's sensing region),
against the packages it senses that no observed hub has chosen; it applies only its own drones' part.

Ties (p saturates at exactly 1 once the slack exceeds the travel time's support) are decided by an
exact lexicographic objective (:func:`lexicographic_assignment`): the largest total p; among the
assignments within PACKAGE_TIE / (4 K) of it (K the view's packages; totals closer than that count as
equal), the tie rule's preferred packages (the largest sum of the
chosen columns' preference weights, :mod:`agents.ties`); then a fixed order of (drone, package)
pairs that makes the optimum unique. Every level is separable over pairs with weights that depend
only on the drone and the package, so the optimum restricted to a subset of drones is the optimum of
that subset: with every hub seeing every package under the complete graph the hubs' turns reproduce
the centralised assignment exactly.
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from agents.policy import IDLE, LIST_PAIRS, HubView, ViewLists
from world.streams import counter_uniform_array, counter_uniform_pair

PACKAGE_TIE = 1e-9  # the weight of the tie rule's preference, against the total p
_PAIR_KEY = 0x5EED_0F_71E5


_MARGIN = 1e-13  # hundreds of ulps of a two-row solve's totals (<= 2), a small fraction of the pair hash's gaps
_SCALAR_PAIRS = 128  # up to this many pairs, remembered scalar hashes cost less than numpy's calls
_pair = functools.lru_cache(maxsize=1 << 16)(functools.partial(counter_uniform_pair, _PAIR_KEY))


@functools.lru_cache(maxsize=1 << 14)
def _pair_row(drone: int, tasks: tuple[int, ...]) -> tuple[float, ...]:
    """The pair hash of a drone with each of a turn's packages (a hub's next turns often see the same)."""
    return tuple([_pair(drone, k) for k in tasks])


def pair_hash(drones: np.ndarray, tasks: np.ndarray) -> np.ndarray:
    """(n, m) the fixed uniform of each (drone, package) pair."""
    if len(drones) * len(tasks) > _SCALAR_PAIRS:
        return counter_uniform_array(_PAIR_KEY, drones[:, None], tasks[None, :])
    columns = tasks.tolist()
    return np.array([[_pair(d, k) for k in columns] for d in drones.tolist()]).reshape(len(drones), len(tasks))


def lexicographic_assignment(p: np.ndarray, drones: np.ndarray, tasks: np.ndarray, ranks: np.ndarray,
                             columns: int) -> tuple[np.ndarray, np.ndarray]:
    """Rows and columns of the assignment of ``p`` (n, m) that maximises, in this order: the total p;
    the sum of (columns - rank) / columns over the chosen columns (``ranks``: each column's place in
    the tie rule's order among ``columns``); a fixed hash of (drone, package) per pair.

    One perturbed solve does it when its total p is the unperturbed optimum's (within the tolerance
    below); if not, the perturbation is shrunk and the solve repeated, and after three tries the
    unperturbed optimum is returned: the total p is never below the optimum. Why the rest is exact:
    preference sums of two assignments differ by a multiple of 1/columns, so their weighted difference
    (at least eps / columns) beats the whole pair hash (below eps / (2 columns)) and any total-p
    difference within the tolerance eps / (4 columns). The unperturbed optimum is solved for only when
    the first perturbed solve falls short of an upper bound on it (each row's best p summed, or each
    column's): reaching the bound, that solve is the one the optimum would have accepted.
    """
    from scipy.optimize import linear_sum_assignment  # only a Hungarian hub's process needs SciPy

    reachable = p > 0.0
    plain = np.where(reachable, p, 0.0)
    preference = (columns - ranks) / columns
    pair = pair_hash(drones, tasks)
    eps = PACKAGE_TIE
    best = None
    for _ in range(3):
        weight = np.where(reachable, p + eps * preference + (eps / (2 * columns * (len(drones) + 1))) * pair, 0.0)
        r, c = linear_sum_assignment(weight, maximize=True)
        total = plain[r, c].sum()
        if best is None:
            bound = min(plain.max(axis=1).sum(), plain.max(axis=0).sum())
            if total >= bound - eps / (8 * columns):
                return r, c
            rows, cols = linear_sum_assignment(plain, maximize=True)
            best = plain[rows, cols].sum()
        if total >= best - eps / (4 * columns):
            return r, c
        eps *= 1e-3
    return rows, cols


def small_assignment(rows: Sequence[Sequence[float]], of: list[int], drones: list[int], tasks: list[int],
                     ranks: list[int], columns: int) -> list[tuple[int, int]] | None:
    """:func:`lexicographic_assignment`'s pairs with p > 0 for a small turn given as lists (where numpy's
    calls cost more than the arithmetic): drone i's p is ``rows[of[i]]`` (the drones of one hub share
    a row, whose sums with the preference are made once). Its first perturbed try, from the same weights
    made by the same operations; None where it would try again, or where the answer here could differ
    from its by a rounding: solve those with it.

    The first try is the assignment of largest total weight, positive exactly on the pairs with p > 0.
    Where one side has one or two members it is found by enumeration: each member needs only its
    s + 1 heaviest partners (s <= 2 members), since a member matched beyond them could move to one of
    the two or more of them still free, to an assignment at least as heavy and other than the best; so
    the best and the second best of these few are those of all. Where the members are packages, only
    the drones of the hubs that reach each are weighed (the others' weights are 0).
    With one member the solve finds the heaviest pair exactly (it subtracts every weight from the
    largest, and only the largest gives 0): a tie is the only doubt, and the try's upper bound is that
    member's largest p, exactly. With two, the best must be ahead of the second by more than _MARGIN.
    Larger ones take one solve of the same weights. Short of the bound, the unperturbed optimum is
    solved for as there (with one member it is the bound). Each decision to stop at the first try (its
    total against the bound, then against the optimum) must not be within _MARGIN of its threshold,
    where the order of a sum could change it.
    """
    n, m = len(of), len(tasks)
    eps = PACKAGE_TIE
    scale = eps / (2 * columns * (n + 1))
    preference = [eps * ((columns - r) / columns) for r in ranks]
    # p + preference, positive exactly where p is (every preference is)
    bases = [[v + w if v > 0.0 else 0.0 for v, w in zip(row, preference)] for row in rows]
    slack = eps / (8 * columns)
    small = min(n, m)
    transposed = n > m

    def drone_weights() -> list[list[float]]:  # each drone's row of the try's weights
        key = tuple(tasks)
        return [[b + scale * h if b > 0.0 else 0.0 for b, h in zip(bases[g], _pair_row(d, key))]
                for d, g in zip(drones, of)]

    if small > 2:
        from scipy.optimize import linear_sum_assignment

        if n * m > _SCALAR_PAIRS:  # the same operations on arrays
            base = np.array(bases)[of]
            weight = np.where(base > 0.0, base + scale * pair_hash(np.array(drones), np.array(tasks)), 0.0)
        else:
            weight = np.array(drone_weights())
        r, c = linear_sum_assignment(weight, maximize=True)
        pairs = [(i, j) for i, j in zip(r.tolist(), c.tolist()) if rows[of[i]][j] > 0.0]
    else:
        if transposed:  # the members are the packages: per package, only the drones of hubs that reach it
            spans, end = [], 0  # (hub's row, its first drone, the drone after its last)
            for g, same in itertools.groupby(of):
                spans.append((g, end, end := end + len(list(same))))
            members = []
            for j, task in enumerate(tasks):
                column = [0.0] * n
                for g, first, stop in spans:
                    b = bases[g][j]
                    if b > 0.0:
                        column[first:stop] = [b + scale * _pair(d, task) for d in drones[first:stop]]
                members.append(column)
        else:
            members = drone_weights()
        if small == 1:
            side = members[0]
            w = max(side)
            if w == 0.0:
                return []
            if side.count(w) > 1:
                return None
            i, j = (side.index(w), 0) if transposed else (0, side.index(w))
            best = max(rows[0]) if n == 1 else max(row[0] for row in rows)  # the bound, and the optimum
            return [(i, j)] if rows[of[i]][j] >= best - eps / (4 * columns) else None
        tops = [sorted(((w, j) for j, w in enumerate(row) if w > 0.0), reverse=True)[:3] for row in members]
        candidates = [(0.0, ()), *((w, ((a, j),)) for a, top in enumerate(tops) for w, j in top),
                      *((w + v, ((0, j), (1, k))) for w, j in tops[0] for v, k in tops[1] if j != k)]
        candidates.sort(key=lambda c: c[0], reverse=True)
        if len(candidates) > 1 and candidates[0][0] - candidates[1][0] <= _MARGIN:
            return None
        pairs = sorted((j, a) if transposed else (a, j) for a, j in candidates[0][1])
    total = sum(rows[of[i]][j] for i, j in pairs)
    highest = [max(row) for row in rows]
    bound = min(sum(highest[g] for g in of), sum(max(column) for column in zip(*rows)))
    if total - (bound - slack) > _MARGIN:
        return pairs
    if total - (bound - slack) >= -_MARGIN:
        return None
    from scipy.optimize import linear_sum_assignment

    r, c = linear_sum_assignment(np.array([rows[g] for g in of]), maximize=True)
    best = sum(rows[of[i]][j] for i, j in zip(r.tolist(), c.tolist()))
    return pairs if total - (best - eps / (4 * columns)) > _MARGIN else None


@dataclass(frozen=True)
class Hungarian:
    max_rounds: int = 1
    name: str = "hungarian"
    plans_for_peers: bool = True
    global_view: bool = False
    centralisable: bool = True  # tested: tests/agents/test_central.py, mrta check-policy

    def respond(self, view: HubView) -> np.ndarray:
        n, k = view.p.shape
        if (n + len(view.pending_drones)) * k < LIST_PAIRS:
            return np.array(self.respond_lists(ViewLists.of(view)), dtype=int)
        free = np.flatnonzero(~view.claimed)
        if n == 0 or free.size == 0:
            return np.full(n, IDLE)
        p, ids, tasks = view.p, view.drones, view.tasks
        if len(view.pending_drones):
            p, ids = np.vstack([p, view.pending]), np.concatenate([ids, view.pending_drones])
        if free.size < k:
            p, tasks = p[:, free], tasks[free]
        rows, cols = lexicographic_assignment(p, ids, tasks, free, k)
        x = [IDLE] * n
        columns = free.tolist()
        for r, c in zip(rows.tolist(), cols.tolist()):
            if r < n and p[r, c] > 0.0:
                x[r] = columns[c]
        return np.array(x, dtype=int)

    def respond_lists(self, view: ViewLists) -> list[int]:
        n, k = len(view.drones), len(view.tasks)
        free = [c for c, f in enumerate(view.claim_fail) if not f < 1.0]
        if n == 0 or not free:
            return [IDLE] * n
        # each drone's p over the free columns; consecutive drones with the same share a row (a hub's do)
        flat = view.p + view.pending if view.pending else view.p
        rows: list[tuple[float, ...]] = []
        of: list[int] = []
        if len(flat) == k:  # a lone drone (most turns): its row
            rows.append(tuple(flat) if len(free) == k else tuple([flat[c] for c in free]))
            of.append(0)
        else:
            cells = zip(*[iter(flat)] * k) if len(free) == k else zip(*[flat[c::k] for c in free])
            for row, same in itertools.groupby(cells):
                of += [len(rows)] * len(list(same))
                rows.append(row)
        ids = view.drones + view.pending_drones
        tasks = [view.tasks[c] for c in free]
        pairs = small_assignment(rows, of, ids, tasks, free, k)
        if pairs is None:
            solved = lexicographic_assignment(np.array([rows[g] for g in of], dtype=float), np.array(ids),
                                              np.array(tasks), np.array(free), k)
            pairs = list(zip(solved[0].tolist(), solved[1].tolist()))
        x = [IDLE] * n
        for r, c in pairs:
            if r < n and rows[of[r]][c] > 0.0:
                x[r] = free[c]
        return x
