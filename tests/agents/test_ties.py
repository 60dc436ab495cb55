"""The tie rule: each rule picks what it says among exactly equal candidates, for every policy, and
Hungarian's secondary objective never costs total weight."""

import itertools

import numpy as np
import pytest

from agents.hungarian import PACKAGE_TIE, lexicographic_assignment
from agents.infoset import TaskBook
from agents.policy import IDLE, HubView
from agents.registry import make_policy
from agents.ties import TieRule
from agents import setup
from comms.local import run_episode
from agents.registry import load_config as load
from world.scenario import city_map
from world.streams import counter_uniform_array
from world.tasks import Task
from world.travel import Spread

# Four packages close to hub 1 with windows far ahead: p = 1 for each, exactly. Numbers and deadlines
# disagree on the order: the lowest number (3) has the latest deadline, package 9 the earliest. Every
# window opens at once, so that SCoBA's expected completion times tie too.
NUMBERS = [3, 5, 7, 9]
DEADLINES = [190.0, 170.0, 180.0, 160.0]


def _book(rule: str, key: int = 99, deadlines=DEADLINES) -> TaskBook:
    config = load()
    scenario = setup.scenario(config)
    lat, lon = scenario.hubs[0]
    book = TaskBook(scenario, Spread.STD, TieRule(rule, key))
    lats = [lat + 0.01 * (i + 1) for i in range(len(NUMBERS))]
    cells = city_map().snap(np.array(lats), np.full(len(lats), lon))
    book.add([Task(id=k, reveal=0, start=100.0, deadline=d, lat=la, lon=lon, cell=int(c))
              for k, d, la, c in zip(NUMBERS, deadlines, lats, cells)][::-1])
    return book


def _view(book: TaskBook, drones: int = 1, t: int = 0) -> HubView:
    cols = book.columns(t)
    k = len(cols.tasks)
    return HubView(t=t, drones=np.arange(drones), hubs=np.ones(drones, int), tasks=cols.tasks, starts=cols.starts,
                   deadlines=cols.deadlines, travel=np.repeat(cols.mu[None, :, 0], drones, 0),
                   p=np.repeat(cols.p[None, :, 0], drones, 0), current=np.full(drones, IDLE),
                   claim_best=np.zeros(k), claim_fail=np.ones(k),
                   pending_drones=np.zeros(0, int), pending=np.zeros((0, k)))


def _random_first(key: int, t: int) -> int:
    u = counter_uniform_array(key, np.int64(t), np.array(NUMBERS))
    return NUMBERS[int(np.argmin(u))]


def test_equal_values_really_tie():
    assert np.all(_view(_book("index")).p == 1.0)


@pytest.mark.parametrize("policy", ["ibr", "hungarian", "scoba"])
@pytest.mark.parametrize("rule", ["index", "deadline", "random"])
def test_each_rule_picks_what_it_says(policy, rule):
    view = _view(_book(rule))
    x = make_policy(load(policy=policy)).respond(view)
    chosen = int(view.tasks[x[0]])
    expected = {"index": 3, "deadline": 9, "random": _random_first(99, 0)}[rule]
    assert chosen == expected


@pytest.mark.parametrize("rule", ["index", "deadline", "random"])
def test_edd_breaks_equal_deadlines_by_the_rule(rule):
    view = _view(_book(rule, deadlines=[150.0] * 4))  # every deadline equal
    x = make_policy(load(policy="edd")).respond(view)
    expected = {"index": 3, "deadline": 3, "random": _random_first(99, 0)}[rule]
    assert int(view.tasks[x[0]]) == expected


def test_edd_prefers_the_earliest_deadline_whatever_the_rule():
    for rule in ("index", "deadline", "random"):
        view = _view(_book(rule))
        assert int(view.tasks[make_policy(load(policy="edd")).respond(view)[0]]) == 9


def test_random_order_is_a_function_of_key_tick_and_package():
    a, b = _book("random", key=5), _book("random", key=5)
    assert [list(a.columns(t).tasks) for t in range(5)] == [list(b.columns(t).tasks) for t in range(5)]
    orders = {tuple(a.columns(t).tasks) for t in range(20)}
    assert len(orders) > 1  # reshuffled from tick to tick
    assert {tuple(_book("random", key=k).columns(0).tasks) for k in range(20)} != {orders.pop()}


@pytest.mark.parametrize("policy", ["ibr", "hungarian", "edd"])
def test_two_drones_take_the_two_preferred_packages(policy):
    view = _view(_book("deadline"), drones=2)
    x = make_policy(load(policy=policy)).respond(view)
    assert sorted(int(view.tasks[c]) for c in x) == [5, 9]  # the two earliest deadlines


def _brute_force(p, ranks, columns):
    """Every assignment of rows to distinct columns (or none): best total p, then best preference."""
    n, m = p.shape
    best = None
    for cols in itertools.product(range(-1, m), repeat=n):
        used = [c for c in cols if c >= 0]
        if len(used) != len(set(used)):
            continue
        total = sum(p[r, c] for r, c in enumerate(cols) if c >= 0 and p[r, c] > 0)
        pref = sum((columns - ranks[c]) / columns for r, c in enumerate(cols) if c >= 0 and p[r, c] > 0)
        if best is None or total > best[0] + 1e-12 or (abs(total - best[0]) <= 1e-12 and pref > best[1] + 1e-12):
            best = (total, pref)
    return best


def test_hungarian_secondary_objective_is_exact_and_never_costs_weight():
    rng = np.random.default_rng(4)
    for _ in range(300):
        n, m = int(rng.integers(1, 4)), int(rng.integers(1, 5))
        # many exact ties: values from a small set, with saturated ones
        p = rng.choice([0.0, 0.25, 0.5, 1.0, 1.0], size=(n, m))
        ranks = rng.permutation(m)
        rows, cols = lexicographic_assignment(p, np.arange(n), np.arange(m) * 7, ranks, m)
        chosen = [(r, c) for r, c in zip(rows, cols) if p[r, c] > 0]
        total = sum(p[r, c] for r, c in chosen)
        pref = sum((m - ranks[c]) / m for _, c in chosen)
        best_total, best_pref = _brute_force(p, ranks, m)
        assert total == pytest.approx(best_total, abs=1e-12)
        assert pref == pytest.approx(best_pref, abs=1e-12)


def test_hungarian_total_weight_never_below_the_unperturbed_optimum():
    from scipy.optimize import linear_sum_assignment

    rng = np.random.default_rng(8)
    for _ in range(300):
        n, m = int(rng.integers(1, 8)), int(rng.integers(1, 12))
        # near-ties below the perturbation's size: where a naive perturbation would lose weight
        p = np.clip(1.0 - rng.integers(0, 3, size=(n, m)) * 1e-11 * rng.random((n, m)), 0, 1) * (rng.random((n, m)) < .8)
        r0, c0 = linear_sum_assignment(p, maximize=True)
        rows, cols = lexicographic_assignment(p, np.arange(n), np.arange(m), rng.permutation(m), m)
        # totals closer than eps / (4 columns) count as equal (agents/hungarian.py); never more is lost
        assert p[rows, cols].sum() >= p[r0, c0].sum() - PACKAGE_TIE / (4 * m)


def test_hungarian_weight_beats_preference_beyond_the_tolerance():
    # package 0 is preferred, package 1 is worth 3e-10 more: more than the tolerance (1.25e-10) but less
    # than the first perturbation's preference (5e-10), so it takes the retry to let weight win
    p = np.array([[1.0 - 3e-10, 1.0]])
    rows, cols = lexicographic_assignment(p, np.arange(1), np.arange(2), np.arange(2), 2)
    assert list(cols) == [1]
    p = np.array([[1.0 - 1e-13, 1.0]])  # within it: the preferred package
    rows, cols = lexicographic_assignment(p, np.arange(1), np.arange(2), np.arange(2), 2)
    assert list(cols) == [0]


@pytest.mark.parametrize("policy", ["ibr", "edd", "hungarian", "scoba"])
def test_each_rule_is_deterministic_per_seed(policy):
    for rule in ("deadline", "random"):
        config = load(policy=policy, ties=rule, seed=5)
        assert run_episode(config, 1).outcomes == run_episode(config, 1).outcomes


def test_the_rule_changes_outcomes():
    """Not vacuous: at the default configuration the rules decide different packages."""
    outcomes = {rule: run_episode(load(policy="ibr", ties=rule, seed=0), 0).outcomes
                for rule in ("index", "deadline", "random")}
    assert len({tuple(o) for o in outcomes.values()}) == 3


def test_pair_hash_is_the_same_bits_scalar_and_vectorised(monkeypatch):
    from agents import hungarian
    from world.streams import counter_uniform_pair

    rng = np.random.default_rng(2)
    drones, tasks = rng.integers(0, 1 << 20, 9), rng.integers(0, 1 << 24, 13)
    vectorised = counter_uniform_array(hungarian._PAIR_KEY, drones[:, None], tasks[None, :])
    assert all(vectorised[i, j] == counter_uniform_pair(hungarian._PAIR_KEY, int(d), int(k))
               for i, d in enumerate(drones) for j, k in enumerate(tasks))
    monkeypatch.setattr(hungarian, "_SCALAR_PAIRS", 10 ** 6)
    assert np.array_equal(hungarian.pair_hash(drones, tasks), vectorised)


def test_hungarian_skips_the_unperturbed_solve_only_where_it_changes_nothing(monkeypatch):
    """The upper bound on the optimum only saves a solve: the assignment is the one found by solving
    the unperturbed problem first, as the method states it."""
    from scipy.optimize import linear_sum_assignment

    from agents import hungarian

    def solve_first(p, drones, tasks, ranks, columns):
        reachable = p > 0.0
        plain = np.where(reachable, p, 0.0)
        rows, cols = linear_sum_assignment(plain, maximize=True)
        best = plain[rows, cols].sum()
        preference = (columns - ranks) / columns
        pair = counter_uniform_array(hungarian._PAIR_KEY, drones[:, None], tasks[None, :])
        eps = PACKAGE_TIE
        for _ in range(3):
            weight = np.where(reachable, p + eps * preference + (eps / (2 * columns * (len(drones) + 1))) * pair, 0.0)
            r, c = linear_sum_assignment(weight, maximize=True)
            if plain[r, c].sum() >= best - eps / (4 * columns):
                return r, c
            eps *= 1e-3
        return rows, cols

    rng = np.random.default_rng(6)
    for _ in range(400):
        n, m = int(rng.integers(1, 9)), int(rng.integers(1, 14))
        p = rng.choice([0.0, 0.3, 1.0, 1.0, 1.0 - 1e-11, 1.0 - 3e-10], size=(n, m)) * (rng.random((n, m)) < 0.8)
        args = (p, rng.permutation(40)[:n], rng.permutation(60)[:m], rng.permutation(m), m)
        expected = solve_first(*args)
        got = lexicographic_assignment(*args)
        assert np.array_equal(got[0], expected[0]) and np.array_equal(got[1], expected[1])
