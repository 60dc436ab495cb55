"""Hungarian's path for small turns gives the SciPy path's assignment: from lists (an enumeration where
one side has one or two members, one solve elsewhere) as from arrays."""

import numpy as np
import pytest

from agents import hungarian
from agents.hungarian import PACKAGE_TIE, Hungarian, small_assignment, lexicographic_assignment
from agents.policy import IDLE, HubView


def _p(rng, n, m):
    """p of a small turn, many of them with exact ties, ties closer than the perturbation, or rows
    shared by the drones of one hub (which only the pair hash tells apart)."""
    kind = int(rng.integers(0, 4))
    if kind == 0:
        return rng.choice([0.0, 0.25, 0.5, 1.0, 1.0], size=(n, m))
    if kind == 1:
        return np.clip(1.0 - rng.integers(0, 3, size=(n, m)) * 1e-11 * rng.random((n, m)), 0, 1) * (rng.random((n, m)) < .8)
    if kind == 2:
        return rng.random((n, m)) * (rng.random((n, m)) < 0.7)
    return rng.choice([0.0, 0.5, 0.9, 1.0, 1.0], size=(3, m))[rng.integers(0, 3, n)]


def _shared(p):
    """The distinct rows of consecutive drones and each drone's row among them (as a hub's turn gives them)."""
    rows, of = [], []
    for row in p:
        if not rows or row != rows[-1]:
            rows.append(row)
        of.append(len(rows) - 1)
    return rows, of


def test_small_assignment_is_the_lexicographic_assignment():
    rng = np.random.default_rng(11)
    compared = declined = shared = short = 0
    for _ in range(4000):
        small, large = int(rng.integers(1, 5)), int(rng.integers(1, 12))
        n, m = (small, large) if rng.random() < 0.5 else (large, small)
        p = _p(rng, n, m)
        columns = m + int(rng.integers(0, 5))
        ranks = rng.choice(columns, m, replace=False)
        drones, tasks = rng.choice(1000, n, replace=False), rng.choice(100000, m, replace=False)
        rows, of = _shared(p.tolist())
        got = small_assignment(rows, of, drones.tolist(), tasks.tolist(), ranks.tolist(), columns)
        assert got == small_assignment(p.tolist(), list(range(n)), drones.tolist(), tasks.tolist(), ranks.tolist(),
                                       columns)  # a row given once for the drones sharing it, or once for each
        shared += len(rows) < n
        if got is None:
            declined += 1
            continue
        rows, cols = lexicographic_assignment(p, drones, tasks, ranks, columns)
        assert got == sorted((int(r), int(c)) for r, c in zip(rows, cols) if p[r, c] > 0)
        compared += 1
        bound = min(p.max(axis=1).sum(), p.max(axis=0).sum())
        short += sum(p[r, c] for r, c in got) < bound - PACKAGE_TIE / (8 * columns)
    assert declined < compared / 5  # most are answered here: near-ties below the perturbation go to the retries
    assert shared > 500  # not vacuous: many turns have drones sharing a row
    assert short > 20  # and first tries short of the bound, which the unperturbed optimum let stand


def test_turns_of_many_hubs_are_the_lexicographic_assignment():
    """Turns as a large hub's are (up to ten hubs of up to ten drones sharing a row, many rows 0 on the
    few free packages, up to 30 of them): the packages' side weighs only the drones of the hubs that
    reach each, the drones' side builds its weights by numpy; neither changes the assignment."""
    rng = np.random.default_rng(13)
    compared = few = skipped = 0
    for _ in range(1500):
        hubs, m = int(rng.integers(1, 11)), int(rng.choice([1, 2, 2, 3, 5, 12, 30]))
        sizes = rng.integers(1, 11, hubs)
        p = np.repeat(_p(rng, hubs, m) * (rng.random((hubs, 1)) < 0.6), sizes, axis=0)
        n = len(p)
        columns = m + int(rng.integers(0, 20))
        ranks = rng.choice(columns, m, replace=False)
        drones, tasks = rng.choice(1000, n, replace=False), rng.choice(100000, m, replace=False)
        rows, of = _shared(p.tolist())
        got = small_assignment(rows, of, drones.tolist(), tasks.tolist(), ranks.tolist(), columns)
        if got is None:
            continue
        r, c = lexicographic_assignment(p, drones, tasks, ranks, columns)
        assert got == sorted((int(i), int(j)) for i, j in zip(r, c) if p[i, j] > 0)
        compared += 1
        few += n > m <= 2
        skipped += n > m <= 2 and any(not any(row) for row in rows) and bool(got)
    assert compared > 1200 and few > 300 and skipped > 50  # many with hubs that reach none of the few


def test_a_first_try_short_of_the_bound_stands_within_the_optimums_tolerance():
    # the preferred package is worth 1e-10 less: below the bound by more than eps / (8 K), within
    # eps / (4 K) of the optimum, so the first try stands (lexicographic_assignment's second test)
    p = np.array([[1.0 - 1e-10, 1.0]])
    assert small_assignment(p.tolist(), [0], [0], [0, 1], [0, 1], 2) == [(0, 0)]
    rows, cols = lexicographic_assignment(p, np.arange(1), np.arange(2), np.arange(2), 2)
    assert list(zip(rows.tolist(), cols.tolist())) == [(0, 0)]


def test_a_first_try_short_of_the_bound_is_left_to_the_retries():
    # the preferred package is worth 3e-10 less: the first try takes it, below the bound by more than
    # the tolerance, and only the retries let weight win (tests/agents/test_ties.py)
    p = [[1.0 - 3e-10, 1.0]]
    assert small_assignment(p, [0], [0], [0, 1], [0, 1], 2) is None
    view = HubView(t=0, drones=np.arange(1), hubs=np.ones(1, int), tasks=np.arange(2), starts=np.zeros(2),
                   deadlines=np.zeros(2), travel=np.ones((1, 2)), p=np.array(p), current=np.full(1, IDLE),
                   claim_best=np.zeros(2), claim_fail=np.ones(2), pending_drones=np.zeros(0, int),
                   pending=np.zeros((0, 2)))
    assert Hungarian().respond(view).tolist() == [1]


def test_a_tie_only_the_solvers_rounding_could_break_is_left_to_it():
    # two drones of one hub, two packages they value alike and prefer alike only by the pair hash:
    # a gap of the hash this small is within the margin, so the solver decides
    p = [[1.0, 1.0], [1.0, 1.0]]
    margin = hungarian._MARGIN
    found = None
    for d in range(2000):
        a = hungarian._pair(0, d) - hungarian._pair(0, d + 1) - hungarian._pair(1, d) + hungarian._pair(1, d + 1)
        if abs(a) * hungarian.PACKAGE_TIE / (2 * 2 * 3) < margin:
            found = d
            break
    assert found is not None
    assert small_assignment(p[:1], [0, 0], [0, 1], [found, found + 1], [0, 0], 2) is None


def _view(rng, n, k, pending):
    p_hub = _p(rng, 1, k)[0]
    claims = rng.choice([0.0, 0.0, 0.5, 1.0], k)
    of = rng.integers(0, 3, pending)
    weighed = _p(rng, 3, k)[of] if pending else np.zeros((0, k))
    return HubView(t=0, drones=rng.choice(50, n, replace=False), hubs=np.ones(n, int), tasks=rng.choice(500, k, replace=False),
                   starts=np.zeros(k), deadlines=np.zeros(k), travel=np.ones((n, k)), p=np.repeat(p_hub[None, :], n, 0),
                   current=np.full(n, IDLE), claim_best=claims, claim_fail=1 - claims,
                   pending_drones=rng.choice(np.arange(50, 100), pending, replace=False), pending=weighed)


def test_the_policy_answers_from_lists_as_from_arrays(monkeypatch):
    rng = np.random.default_rng(12)
    views = [_view(rng, int(rng.integers(1, 5)), int(rng.integers(1, 10)), int(rng.integers(0, 12)))
             for _ in range(1000)]
    from_lists = [Hungarian().respond(v).tolist() for v in views]
    monkeypatch.setattr(hungarian, "LIST_PAIRS", 0)
    assert from_lists == [Hungarian().respond(v).tolist() for v in views]
    assert sum(x != [IDLE] * len(x) for x in from_lists) > 400  # not vacuous: drones are sent


@pytest.mark.parametrize("n,k", [(0, 3), (2, 0)])
def test_nobody_or_nothing_to_assign(n, k):
    view = HubView(t=0, drones=np.arange(n), hubs=np.ones(n, int), tasks=np.arange(k), starts=np.zeros(k),
                   deadlines=np.zeros(k), travel=np.ones((n, k)), p=np.ones((n, k)), current=np.full(n, IDLE),
                   claim_best=np.zeros(k), claim_fail=np.ones(k), pending_drones=np.zeros(0, int),
                   pending=np.zeros((0, k)))
    assert Hungarian().respond(view).tolist() == [IDLE] * n
