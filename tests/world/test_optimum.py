"""Each planning step against its optimal assignment: W <= W*, W* is the assignment optimum, and the
all-seeing centralised Hungarian attains it at every step."""

import itertools
import json

import numpy as np
import pytest

from comms.cli import main
from comms.local import run_centralized_episode, run_episode
from agents.registry import load_config as load
from world.optimum import assignment_optimum, poa_bound, poa_summary, profile_welfare

SHORT = dict(horizon=80, arrivals_until=40, poa=True)


def brute_force_optimum(w: np.ndarray) -> float:
    """max over every profile (each row idle or any column, columns repeated too) of the welfare."""
    n, k = w.shape
    return max(profile_welfare(w, choice) for choice in itertools.product(range(-1, k), repeat=n))


@pytest.mark.parametrize("shape", [(1, 3), (3, 2), (3, 4), (4, 4)])
def test_assignment_optimum_is_the_welfare_maximum(shape):
    rng = np.random.default_rng(sum(shape))
    for _ in range(20):
        w = rng.random(shape) * (rng.random(shape) < 0.7)
        assert assignment_optimum(w) == pytest.approx(brute_force_optimum(w), abs=1e-12)


def test_bound_values():
    assert poa_bound(1) == 0.5
    assert [poa_bound(g) for g in (2, 5)] == [1 / 3, 1 / 6]
    with pytest.raises(ValueError):
        poa_bound(0)


@pytest.mark.parametrize("policy,graph", [("ibr", "complete"), ("ibr", "gamma3"), ("ibr", "empty"), ("edd", "ring"),
                                          ("edd", "complete"), ("hungarian", "star"), ("hungarian", "complete"),
                                          ("scoba", "complete")])
def test_dispatched_welfare_never_exceeds_the_optimum(policy, graph):
    config = load(None, policy=policy, graph=graph, **SHORT)
    for trial in range(2):
        steps = run_episode(config, trial).welfare
        assert steps, "no step recorded"
        for t, w, opt in steps:
            assert 0.0 <= w <= opt + 1e-12, (t, w, opt)
            assert opt > 0.0


def test_ibr_meets_the_full_information_guarantee():
    """Under the complete graph every step IBR converges on is a Nash equilibrium of a valid utility
    game: W / W* >= 1/2 (and the sensing limits hold for the optimum too, so nothing else enters)."""
    config = load(None, **SHORT)
    summary = poa_summary(run_episode(config, trial).welfare for trial in range(3))
    assert summary["poa_steps"] > 0 and summary["poa_min"] >= poa_bound(1)


@pytest.mark.parametrize("centralised", [True, False])
def test_all_seeing_hungarian_attains_the_optimum_at_every_step(centralised):
    config = load(None, policy="hungarian", sensing_radius_km=100.0, **SHORT)
    run = run_centralized_episode if centralised else run_episode
    for trial in range(2):
        steps = run(config, trial).welfare
        assert len(steps) > 10
        for t, w, opt in steps:
            # the policy's tie-break perturbs weights by less than 1e-9 per pair
            assert w == pytest.approx(opt, abs=1e-7), t


def test_sparse_information_costs_welfare_at_some_step():
    """The yardstick can tell: with no hub observing another, some step falls short of its optimum."""
    config = load(None, graph="empty", **SHORT)
    ratios = [w / opt for trial in range(2) for _, w, opt in run_episode(config, trial).welfare]
    assert min(ratios) < 1.0


def test_measuring_changes_no_outcome():
    on, off = (load(None, policy="ibr", graph="ring", horizon=80, arrivals_until=40, poa=p) for p in (True, False))
    a, b = run_episode(on, 0), run_episode(off, 0)
    assert a.outcomes == b.outcomes and b.welfare is None and a.welfare


def test_simulate_reports_the_ratio_and_the_bound(capsys):
    assert main(["simulate", "--poa", "--graph", "gamma2", "--trials", "2", "--workers", "1", "--horizon", "60",
                 "--arrivals-until", "30", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["poa_bound"] == pytest.approx(1 / 3) and out["poa_steps"] > 0
    assert out["poa_min"] <= out["poa_p5"] <= out["poa_mean"] <= 1.0
    assert main(["simulate", "--trials", "1", "--horizon", "20", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["poa_mean"] is None and out["poa_bound"] is None


def test_a_poa_sweep_draws_the_ratio_against_gamma(tmp_path):
    from comms.experiments import rows
    from comms.experiments.run import run_sweep
    from comms.experiments.sweep import load_sweep, shipped

    text = shipped()["poa"].read_text()
    text = text.replace('policies = ["ibr", "edd", "hungarian"]', 'policies = ["ibr"]')
    text = text.replace('values = ["complete", "gamma2", "gamma3", "gamma4", "gamma5", "ring", "star", "empty"]',
                        'values = ["complete", "empty"]')
    (tmp_path / "poa.toml").write_text(text)
    done = run_sweep(load_sweep(str(tmp_path / "poa.toml")), tmp_path / "out", quick=True, workers=1)
    table = rows.read_csv(tmp_path / "out" / done.csv)
    assert {r["graph"] for r in table} == {"complete", "empty"}
    for r in table:
        assert r["poa_steps"] > 0 and 0.0 <= r["poa_min"] <= r["poa_p5"] <= r["poa_mean"] <= 1.0
    assert min(r["poa_min"] for r in table if r["graph"] == "complete") >= poa_bound(1)
    for figure in done.figures:
        assert (tmp_path / "out" / figure).stat().st_size > 10_000
    # the report's table: per graph the step-weighted mean, beside the bound, and the trials' optima
    from comms.experiments.report import write_report

    path, _, of_optimum = write_report(tmp_path / "out")
    steps = sum(r["poa_steps"] for r in table if r["graph"] == "complete")
    mean = sum(r["poa_mean"] * r["poa_steps"] for r in table if r["graph"] == "complete") / steps
    assert f"| complete | 1 | 0.500 | IBR | {steps} | {mean:.4f} |" in path.read_text()
    assert {e["graph"] for e in of_optimum} == {"complete", "empty"}
