"""The policies' kernels give the same bits compiled (numba) and interpreted (lists), and IBR's
kernel is Algorithm 1's scan over the marginal contributions U_i(k) as :func:`marginal_gains` defines them."""

import subprocess
import sys

import numpy as np
import pytest

from agents import kernels
from agents.edd import EDD
from agents.ibr import IBR, marginal_gains
from agents.policy import IDLE, HubView, ViewLists
from comms.local import run_episode
from agents.registry import load_config as load

numba = pytest.importorskip("numba", reason="the fast extra is part of the test extra")


def _view(rng, n, k):
    p = np.round(rng.random((n, k)), 1) * (rng.random((n, k)) < 0.8)  # rounded: many exact ties
    c = np.round(rng.random(k), 1) * (rng.random(k) < 0.3)
    current = rng.integers(-1, k, n) if k else np.full(n, IDLE)
    return HubView(t=0, drones=np.arange(n), hubs=np.ones(n, int), tasks=np.arange(k), starts=np.zeros(k),
                   deadlines=np.round(rng.random(k) * 5), travel=np.ones((n, k)), p=p, current=current,
                   claim_best=c, claim_fail=1 - c, pending_drones=np.zeros(0, int), pending=np.zeros((0, k)))


def _by_definition(view, welfare):
    x = view.current.tolist()
    for i in range(len(x)):
        gains = marginal_gains(view, x, i, welfare)
        x[i] = int(gains.argmax()) if gains.size and gains.max() > 0.0 else IDLE
    return x


@pytest.mark.parametrize("welfare", ["max", "at-least-one"])
def test_ibr_both_ways_and_by_definition(monkeypatch, welfare):
    rng = np.random.default_rng(3)
    for _ in range(300):
        view = _view(rng, int(rng.integers(0, 9)), int(rng.integers(0, 12)))
        out = {}
        for mode in ("python", "numba"):
            monkeypatch.setattr(kernels, "MODE", mode)
            out[mode] = IBR(welfare=welfare).respond(view).tolist()
        assert out["python"] == out["numba"] == _by_definition(view, welfare)


def test_edd_both_ways(monkeypatch):
    rng = np.random.default_rng(4)
    for _ in range(300):
        view = _view(rng, int(rng.integers(0, 9)), int(rng.integers(0, 12)))
        out = {}
        for mode in ("python", "numba"):
            monkeypatch.setattr(kernels, "MODE", mode)
            out[mode] = EDD().respond(view).tolist()
        assert out["python"] == out["numba"]
        free = (~view.claimed).tolist()
        for i, k in enumerate(out["python"]):  # the rule as stated
            reachable = [c for c in range(len(free)) if free[c] and view.p[i, c] > 0.0]
            assert k == (min(reachable, key=lambda c: view.deadlines[c]) if reachable else IDLE)
            if k != IDLE:
                free[k] = False


def _one_row(rng, n, k):
    """A hub's own drones: one row of p for all (rounded: many exact ties, with the claims too)."""
    row = (np.round(rng.random(k), 1) * (rng.random(k) < 0.8)).tolist()
    claims = (np.round(rng.random(k), 1) * (rng.random(k) < 0.4)).tolist()
    current = rng.integers(-1, k, n).tolist() if k else [IDLE] * n
    deadlines = np.round(rng.random(k) * 5).tolist()
    return row, claims, current, deadlines


def test_one_row_kernels_are_the_kernels():
    """A hub's own drones share one row of p: the short scans give what the kernels give on the rows."""
    rng = np.random.default_rng(5)
    for _ in range(2000):
        n, k = int(rng.integers(0, 9)), int(rng.integers(0, 12))
        row, claims, current, deadlines = _one_row(rng, n, k)
        x, fast = list(current), list(current)
        kernels.ibr_respond(row * n, claims, [1.0 - c for c in claims], x, True, [0.0] * k)
        kernels.ibr_respond_one_row(row, claims, fast)
        assert fast == x
        free = [c == 0.0 for c in claims]
        x, fast = [IDLE] * n, [IDLE] * n
        kernels.edd_respond(row * n, deadlines, list(free), x)
        kernels.edd_respond_one_row(row, deadlines, free, fast)
        assert fast == x


def test_lone_drone_kernels_are_the_kernels():
    """A lone drone's short answers are what the kernels give for one drone, under both welfares."""
    rng = np.random.default_rng(7)
    for _ in range(2000):
        k = int(rng.integers(0, 12))
        row, claims, current, deadlines = _one_row(rng, 1, k)
        fail = (np.round(rng.random(k), 1) * (rng.random(k) < 0.5)).tolist() if rng.random() < 0.5 else [1.0 - c for c in claims]
        for use_max in (True, False):
            x = list(current)
            kernels.ibr_respond(row, claims, fail, x, use_max, [0.0] * k)
            assert kernels.ibr_respond_alone(row, claims, fail, use_max) == x[0]
        x = [IDLE]
        kernels.edd_respond(row, deadlines, [not f < 1.0 for f in fail], x)
        assert kernels.edd_respond_alone(row, deadlines, fail) == x[0]
    for row, claims in (([np.nan, 0.5], [0.0, 0.0]), ([0.5, 0.7], [np.nan, 0.0]), ([np.nan], [0.0])):  # NaN passed over
        for use_max in (True, False):
            x = [IDLE]
            kernels.ibr_respond(row, claims, [1.0 - c for c in claims], x, use_max, [0.0] * len(row))
            assert kernels.ibr_respond_alone(row, claims, [1.0 - c for c in claims], use_max) == x[0]


@pytest.mark.parametrize("policy", [IBR(), EDD()])
def test_one_row_views_take_the_short_scan(monkeypatch, policy):
    """The policies' list path on a hub's view (one row of p for all its drones) runs the short scan
    and answers what the general kernel answers; a view whose rows differ runs the general kernel."""
    rng = np.random.default_rng(6)
    row, claims, current, deadlines = _one_row(rng, 6, 8)
    fail = [1.0 - c for c in claims]
    view = ViewLists(0, list(range(6)), list(range(8)), deadlines, row * 6, current, claims, fail, [], [])
    general = list(current) if isinstance(policy, IBR) else [IDLE] * 6
    if isinstance(policy, IBR):
        kernels.ibr_respond(view.p, claims, fail, general, True, [0.0] * 8)
    else:
        kernels.edd_respond(view.p, deadlines, [not f < 1.0 for f in fail], general)
    assert policy.respond_lists(view) == general
    monkeypatch.setattr(kernels, "ibr_respond_one_row" if isinstance(policy, IBR) else "edd_respond_one_row", None)
    with pytest.raises(TypeError):  # the short scan is the one that ran
        policy.respond_lists(view)
    assert len(policy.respond_lists(view._replace(p=row * 5 + [0.5] * 8))) == 6


def test_auto_picks_by_size(monkeypatch):
    monkeypatch.setattr(kernels, "MODE", "auto")
    assert kernels.IBR.pick(kernels.COMPILE_FROM - 1) is None
    assert kernels.IBR.pick(kernels.COMPILE_FROM) is not None
    monkeypatch.setattr(kernels, "MODE", "python")
    assert kernels.IBR.pick(10 ** 6) is None
    monkeypatch.setattr(kernels, "MODE", "nonsense")
    with pytest.raises(ValueError):
        kernels.IBR.pick(10 ** 6)


@pytest.mark.parametrize("case", [dict(policy="ibr", depots=10, drones=100, horizon=60),
                                  dict(policy="ibr", welfare="at-least-one", graph="ring", depots=10, drones=100, horizon=60),
                                  dict(policy="edd", depots=10, drones=100, horizon=60, ties="random"),
                                  dict(policy="ibr", ties="deadline")], ids=lambda c: "-".join(map(str, c.values())))
def test_episodes_equal_both_ways(monkeypatch, case):
    config = load(seed=8, **case)
    results = []
    for mode in ("python", "numba"):
        monkeypatch.setattr(kernels, "MODE", mode)
        results.append(run_episode(config, 0))
    assert results[0].outcomes == results[1].outcomes and results[0].rounds == results[1].rounds


@pytest.mark.parametrize("policy, welfare, loaded", [("ibr", "at-least-one", 1), ("ibr", "max", 0), ("edd", "max", 0)])
def test_a_warmed_hub_loads_no_kernel_during_its_trial(policy, welfare, loaded):
    """setup.warm makes the compiled kernel a hub process's run needs before the hub is ready: the
    episode's turns (read-only rows, claimed packages, every size) find it (in a fresh interpreter:
    another test here may have loaded it already). IBR under welfare max and EDD need none: a hub's
    turns are one row's short scans at every size."""
    code = f"""
from agents import kernels, setup
from agents.registry import load_config
from comms.local import run_episode
config = load_config(None, policy={policy!r}, welfare={welfare!r}, depots=10, drones=100, horizon=40)
kernel = kernels.{policy.upper()}
assert kernel.compiled() is not None and not kernel.compiled().signatures
setup.warm(config, 1)
warmed = list(kernel.compiled().signatures)
run_episode(config, 0)
print(len(warmed), len(kernel.compiled().signatures))
"""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.split() == [str(loaded), str(loaded)]
