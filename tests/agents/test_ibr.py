from collections import Counter

import numpy as np
import pytest

from agents.ibr import IBR, marginal_gains
from agents.policy import IDLE, HubView
from agents.registry import load_config as load
from comms.local import run_episode
from world.world import World


def _view(rng, n, k, claims=True):
    p = np.round(rng.random((n, k)), 2) * (rng.random((n, k)) < 0.85)
    c = (rng.random(k) * (rng.random(k) < 0.3)) if claims else np.zeros(k)
    return HubView(t=0, drones=np.arange(n), hubs=np.ones(n, int), tasks=np.arange(k), starts=np.zeros(k), deadlines=np.zeros(k), travel=np.ones((n, k)), p=p,
                   current=np.full(n, IDLE), claim_best=c, claim_fail=1 - c,
                   pending_drones=np.zeros(0, int), pending=np.zeros((0, k)))


def _converge(policy, view, rounds=500):
    x = view.current
    for _ in range(rounds):
        new = policy.respond(view._replace(current=x))
        if np.array_equal(new, x):
            return x
        x = new
    raise AssertionError("no convergence")


@pytest.mark.parametrize("welfare", ["max", "at-least-one"])
def test_converged_profile_is_a_nash_equilibrium(welfare):
    rng = np.random.default_rng(7)
    ibr = IBR(welfare=welfare)
    for _ in range(200):
        view = _view(rng, int(rng.integers(1, 7)), int(rng.integers(1, 9)))
        x = _converge(ibr, view)
        for i in range(len(x)):
            gains = marginal_gains(view, x, i, welfare)
            mine = gains[x[i]] if x[i] != IDLE else 0.0
            assert mine >= gains.max() - 1e-12 and mine >= 0.0


def test_marginal_contribution_of_the_max_welfare():
    view = HubView(t=0, drones=np.arange(2), hubs=np.ones(2, int), tasks=np.arange(2), starts=np.zeros(2), deadlines=np.zeros(2), travel=np.ones((2, 2)),
                   p=np.array([[0.9, 0.5], [0.6, 0.4]]), current=np.array([IDLE, 0]),
                   claim_best=np.array([0.0, 0.45]), claim_fail=np.array([1.0, 0.55]),
                   pending_drones=np.zeros(0, int), pending=np.zeros((0, 2)))
    # drone 0 facing drone 1 on package 0 (0.6) and an observed claim of 0.45 on package 1
    np.testing.assert_allclose(marginal_gains(view, view.current, 0, "max"), [0.3, 0.05])
    np.testing.assert_allclose(marginal_gains(view, view.current, 0, "at-least-one"), [0.9 * 0.4, 0.5 * 0.55])
    assert IBR().respond(view)[0] == 0


def test_ties_go_to_the_lowest_package_and_zero_gain_stays_idle():
    view = HubView(t=0, drones=np.arange(1), hubs=np.ones(1, int), tasks=np.arange(3), starts=np.zeros(3), deadlines=np.zeros(3), travel=np.ones((1, 3)),
                   p=np.array([[0.0, 1.0, 1.0]]), current=np.array([2]),
                   claim_best=np.zeros(3), claim_fail=np.ones(3),
                   pending_drones=np.zeros(0, int), pending=np.zeros((0, 3)))
    assert IBR().respond(view)[0] == 1
    blocked = view._replace(claim_best=np.ones(3), claim_fail=np.zeros(3))
    assert IBR().respond(blocked)[0] == IDLE


def _duplicates(monkeypatch, config, trials):
    """Packages that got two or more drones in one step, and wasted trips, over the trials."""
    per_tick = Counter()
    original = World.dispatch

    def dispatch(world, t, hub, choices):
        for _, task in choices:
            per_tick[(trial, t, task)] += 1
        return original(world, t, hub, choices)

    monkeypatch.setattr(World, "dispatch", dispatch)
    wasted = 0
    for trial in range(trials):
        wasted += run_episode(config, trial).wasted_trips
    return sum(1 for n in per_tick.values() if n > 1), wasted


def test_complete_graph_never_sends_two_drones_to_one_package(monkeypatch):
    dup, _ = _duplicates(monkeypatch, load(policy="ibr", conflict="high", seed=1), 6)
    assert dup == 0


def test_empty_graph_can(monkeypatch):
    dup, wasted = _duplicates(monkeypatch, load(policy="ibr", graph="empty", conflict="high", seed=1), 6)
    assert dup > 0 and wasted > 0


def test_under_welfare_max_an_answer_handed_back_is_the_answer_in_any_drone_order():
    """What lets a hub keep a settled proposal (``IBR.settles``): every small hub, exhaustively (one
    row of p shared by the hub's drones, as in every hub view; worth and claims on a coarse grid for
    ties; every start, every order of the second turn), through both scans that answer it."""
    import itertools

    from agents import kernels

    def turn(row, claims, x, one_row):
        x = list(x)
        if one_row:
            kernels.ibr_respond_one_row(row, claims, x)
        else:
            kernels.ibr_respond(row * len(x), claims, [1.0 - c for c in claims], x, True, [0.0] * len(row))
        return x

    cases = 0
    for m, n in [(0, 2), (1, 3), (2, 3), (3, 3), (3, 2), (4, 2)]:
        for row in itertools.product((0.0, 0.5, 1.0), repeat=m):
            for claims in itertools.product((0.0, 0.5), repeat=m):
                for start in itertools.product(range(-1, m), repeat=n):
                    for one_row in (True, False):
                        x = turn(list(row), list(claims), start, one_row)
                        for order in itertools.permutations(range(n)):
                            again = [x[i] for i in order]
                            assert turn(list(row), list(claims), again, one_row) == again, (row, claims, start, order)
                            cases += 1
    assert cases > 100_000
    assert not IBR(welfare="at-least-one").settles and IBR().settles
