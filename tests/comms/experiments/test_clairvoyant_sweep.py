"""A sweep with ``clairvoyant = true``: every trial's world solved once (shared by the cells on it), the
rows carrying the optimum paired per trial with each policy's deliveries, ``mrta report`` giving the
fraction of it per cell; a table written without the columns still reads."""

import csv
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from agents import setup
from agents.registry import load_config
from comms.experiments import rows
from comms.experiments.sweep import cells, load_sweep, world_settings
from world.clairvoyant import solve

pytestmark = pytest.mark.timeout(600)
SWEEP = """
name = "tiny"
title = "A tiny sweep with the clairvoyant optimum"
figure = "late-and-time"
trials = 3
seed = 4
policies = ["ibr", "edd"]
graphs = ["complete", "ring"]
ties = ["index", "deadline"]
clairvoyant = {clairvoyant}
clairvoyant_time_limit_s = 20

[base]
horizon = 50
arrivals_until = 30

[[panels]]
name = "p_new"
title = "Request probability"
parameter = "p_new"
values = [0.25, 0.5]
"""


def mrta(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "comms.cli", *args], capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    root = tmp_path_factory.mktemp("clairvoyant")
    path = root / "tiny.toml"
    path.write_text(SWEEP.format(clairvoyant="true"))
    out = mrta("sweep", str(path), "--out", str(root / "out"), "--workers", "1", "--json")
    assert out.returncode == 0, out.stderr
    return path, root / "out", json.loads(out.stdout)


def test_a_world_is_what_the_hubs_do_not_change():
    base = dict(horizon=50, trials=3)
    same = [load_config(None, **base), load_config(None, **base, policy="edd", graph="ring", ties="random", poa=True,
                                                   max_rounds=3, planner_spread="half-width")]
    assert world_settings(same[0]) == world_settings(same[1])
    for other in (dict(p_new=0.75), dict(seed=1), dict(drones=20), dict(reference={"whole_minute_travel": True}),
                  dict(spread="half-width")):
        assert world_settings(load_config(None, **base, **other)) != world_settings(same[0]), other


def test_every_row_carries_its_worlds_optimum(swept):
    path, out, done = swept
    sweep = load_sweep(str(path))
    # 2 p_new values x 2 policies x 2 graphs x 2 tie rules = 16 cells on 2 worlds of 3 trials
    assert (done["cells"], done["worlds"], done["worlds_run"], done["optima_solved"], done["trials_run"]) == (16, 2, 2, 6, 48)
    table = rows.read_csv(out / "tiny.csv")
    assert len(table) == 48
    by_world: dict[tuple, set] = {}
    for r in table:
        # the bound is an upper bound on every policy whatever the solver reached in its time
        assert r["delivered"] <= r["optimum_bound"] <= r["packages"] and r["optimum"] <= r["optimum_bound"]
        assert r["optimum"] == r["optimum_bound"] or r["optimum_proven"] is False
        by_world.setdefault((r["p_new"], r["trial"]), set()).add((r["optimum"], r["optimum_solve_time_s"]))
    assert len(by_world) == 6 and all(len(v) == 1 for v in by_world.values())  # solved once, shared
    for cell in cells(sweep)[:: len(cells(sweep)) // 2]:  # one cell per world
        for trial in range(cell.config.trials):
            direct = solve(setup.world(cell.config, trial), cell.config.horizon, time_limit_s=20, seed=cell.config.seed)
            row = next(r for r in table if r["cell"] == cell.key and r["trial"] == trial)
            if direct.proven and row["optimum_proven"]:  # else what each found depends on the machine's load
                assert row["optimum"] == direct.delivered


def test_the_report_gives_each_cells_fraction_of_the_optimum(swept):
    _, out, _ = swept
    report = mrta("report", str(out), "--json")
    assert report.returncode == 0, report.stderr
    entries = json.loads(report.stdout)["of_optimum"]
    assert len(entries) == 16 and {e["ties"] for e in entries} == {"index", "deadline"}
    table = rows.read_csv(out / "tiny.csv")
    for e in entries:
        cell = [r for r in table if (r["ties"], r["value"], r["policy"], r["graph"]) == (e["ties"], e["value"], e["policy"], e["graph"])]
        ratios = [r["delivered"] / r["optimum"] for r in cell]
        assert e["trials"] == 3 and e["fraction_mean"] == pytest.approx(np.mean(ratios))
        assert e["fraction_ci95_low"] <= e["fraction_mean"] <= e["fraction_ci95_high"] and e["fraction_of_bound_mean"] <= 1.0
        assert e["proven_fraction"] == np.mean([r["optimum_proven"] is True for r in cell])
    text = (out / "report.md").read_text()
    assert "fraction of the clairvoyant optimum" in text
    ibr = next(e for e in entries if (e["value"], e["policy"], e["graph"], e["ties"]) == ("0.25", "ibr", "complete", "index"))
    assert f"{ibr['fraction_mean']:.3f} [{ibr['fraction_ci95_low']:.3f}, {ibr['fraction_ci95_high']:.3f}]" in text


def test_a_second_run_solves_nothing_and_a_table_without_the_columns_still_reads(swept):
    path, out, _ = swept
    again = json.loads(mrta("sweep", str(path), "--out", str(out), "--json").stdout)
    assert (again["worlds_run"], again["optima_solved"], again["trials_run"], again["written"]) == (0, 0, 0, False)
    with (out / "tiny.csv").open() as f:
        old = [{k: v for k, v in r.items() if k not in rows.CLAIRVOYANT} for r in csv.DictReader(f)]
    older = out / "older.csv"
    with older.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(old[0]))
        writer.writeheader()
        writer.writerows(old)
    table = rows.read_csv(older)
    assert len(table) == 48 and all(math.isnan(r[c]) for r in table for c in rows.CLAIRVOYANT)


def test_off_by_default_and_a_bad_time_limit_is_one_line(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(SWEEP.format(clairvoyant="false").replace("values = [0.25, 0.5]", "values = [0.5]")
                    .replace("trials = 3", "trials = 1"))
    done = json.loads(mrta("sweep", str(path), "--out", str(tmp_path / "out"), "--workers", "1", "--json").stdout)
    assert (done["worlds"], done["optima_solved"]) == (0, 0)
    assert not list((tmp_path / "out" / "cache").glob("clairvoyant-*"))
    assert all(math.isnan(r["optimum"]) for r in rows.read_csv(tmp_path / "out" / "tiny.csv"))
    assert json.loads(mrta("report", str(tmp_path / "out"), "--json").stdout)["of_optimum"] == []
    path.write_text(SWEEP.format(clairvoyant="true").replace("clairvoyant_time_limit_s = 20", "clairvoyant_time_limit_s = 0"))
    bad = mrta("sweep", str(path), "--out", str(tmp_path / "bad"))
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "clairvoyant_time_limit_s" in bad.stderr
    assert not (tmp_path / "bad").exists()
