import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from agents.registry import Config as SimulationConfig
from comms import cli
from comms.experiments import claims, rows
from comms.experiments.report import write_report
from comms.experiments.stats import efficiency_ratio, paired
from comms.experiments.sweep import cells, config_key, load_sweep, shipped
from world.reference import SWITCHES

FIGURES = ("fig3", "fig4", "fig5")
# (cells, distinct configurations): fig3 has 14 panel points x 4 policies, the default configuration
# in three panels; fig4 9 graphs x 3 policies; fig5 4 scenarios x (gamma1..5 + complete), IBR only;
# each under the three tie rules
RULES = ("index", "deadline", "random")
EXPANSION = {"fig3": (56 * 3, 48 * 3), "fig4": (27 * 3, 27 * 3), "fig5": (24 * 3, 24 * 3)}
QUICK_TRIALS = 3


def mrta(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "comms.cli", *args], capture_output=True, text=True, timeout=timeout)


def test_the_three_sweep_files_ship_and_parse():
    assert set(FIGURES) <= shipped().keys()
    for name in FIGURES:
        sweep = load_sweep(name)
        full, quick = cells(sweep), cells(sweep, quick=True)
        assert (len(full), len({c.key for c in full})) == EXPANSION[name]
        assert {c.config.trials for c in full} == {100} and {c.config.seed for c in full} == {0}
        assert {c.config.trials for c in quick} == {QUICK_TRIALS} and {c.config.horizon for c in quick} == {60}
        assert {c.key for c in full}.isdisjoint(c.key for c in quick)
        assert [c.ties for c in full] == [r for r in RULES for _ in range(len(full) // 3)]


def _first_rule(sweep):
    return [c for c in cells(load_sweep(sweep)) if c.ties == "index"]


def test_a_sweep_file_with_an_unknown_tie_rule_fails_in_one_line(tmp_path):
    text = (shipped()["fig4"]).read_text().replace('ties = ["index", "deadline", "random"]', 'ties = ["index", "nosuch"]')
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    out = mrta("sweep", str(bad), "--out", str(tmp_path / "out"))
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and "ties" in out.stderr
    assert not (tmp_path / "out").exists()


def test_fig3_cells_follow_the_paper():
    by = {(c.panel, c.value, c.policy): c.config for c in _first_rule("fig3")}
    assert by[("p_new", "0.75", "edd")].p_new == 0.75 and by[("window", "15", "ibr")].window == 15.0
    for fleet in ("5/50", "5/100", "6/60", "10/100"):
        scoba = by[("fleet", fleet, "scoba")]
        assert (scoba.scoba.max_tasks, scoba.scoba.conflict_threshold) == (20, 20)
        assert f"{scoba.depots}/{scoba.drones}" == fleet
        assert by[("fleet", fleet, "ibr")].scoba == SimulationConfig().scoba
    assert by[("fleet", "5/15", "scoba")] == by[("p_new", "0.5", "scoba")]  # one cell, cached once
    high = by[("conflict", "High", "hungarian")]
    assert (high.conflict.value, high.initial_packages, high.window) == ("high", 100, 45.0)
    assert {c.graph for c in by.values()} == {"complete"}


def test_fig4_and_fig5_graphs():
    fig4 = _first_rule("fig4")
    assert [c.graph for c in fig4 if c.policy == "ibr"] == ["gamma1", "gamma2", "gamma3", "gamma4", "gamma5",
                                                             "complete", "star", "ring", "empty"]
    assert {c.policy for c in fig4} == {"edd", "hungarian", "ibr"}
    assert [c.config.undirected for c in fig4 if c.policy == "ibr"] == [False] * 5 + [True] * 4
    fig5 = _first_rule("fig5")
    assert {c.policy for c in fig5} == {"ibr"}
    assert [c.graph for c in fig5[:6]] == ["gamma1", "gamma2", "gamma3", "gamma4", "gamma5", "complete"]


def test_changing_any_setting_changes_the_cache_key():
    base = SimulationConfig()
    assert config_key(base) == config_key(SimulationConfig())
    for change in ({"horizon": 199}, {"trials": 2}, {"seed": 1}, {"graph": "ring"}, {"window": 30.5}):
        assert config_key(base.model_copy(update=change)) != config_key(base)


@pytest.mark.parametrize("old,new,message", [
    ("trials = 100", "trails = 100", "unknown key 'trails'"),
    ("drones = 15", "dornes = 15", "unknown setting 'dornes'"),
    ('parameter = "graph"', 'parameter = "grpah"', "unknown parameter 'grpah'"),
    ('policies = ["edd", "hungarian", "ibr"]', 'policies = ["scoba"]', "scoba runs only under the complete graph"),
])
def test_bad_sweep_files_exit_2_with_one_line_before_any_work(tmp_path, capsys, old, new, message):
    path = tmp_path / "bad.toml"
    path.write_text(shipped()["fig4"].read_text().replace(old, new, 1))
    assert cli.main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and message in err
    assert not (tmp_path / "out").exists()


def test_a_missing_sweep_file_or_folder_exits_2(tmp_path, capsys):
    assert cli.main(["sweep", "fig9", "--out", str(tmp_path)]) == 2
    assert "fig3, fig4, fig5" in capsys.readouterr().err
    assert cli.main(["report", str(tmp_path)]) == 2
    assert "no sweep results" in capsys.readouterr().err


@pytest.fixture(scope="module")
def quick(tmp_path_factory) -> Path:
    """The three quick sweeps, each through the command line into its own folder."""
    root = tmp_path_factory.mktemp("sweeps")
    for name in FIGURES:
        out = mrta("sweep", name, "--quick", "--out", str(root / name), "--json", timeout=600)
        assert out.returncode == 0, out.stderr
        done = json.loads(out.stdout)
        assert (done["run"], done["cached"], done["written"]) == (EXPANSION[name][1], 0, True)
    return root


@pytest.mark.parametrize("name", FIGURES)
def test_a_quick_sweep_writes_its_table_and_figure(quick, name):
    out = quick / name
    table = rows.read_csv(out / f"{name}-quick.csv")
    assert len(table) == EXPANSION[name][0] * QUICK_TRIALS
    header = (out / f"{name}-quick.csv").read_text().splitlines()[0].split(",")
    assert header == list(rows.COLUMNS) and len(header) == 58 + len(SWITCHES) and {"ties", "gamma_mean", "schedule"} <= set(header)
    for field in set(SimulationConfig.model_fields) - {"scoba", "reference"}:
        assert field in header
    assert {f"reference_{k}" for k in SWITCHES} <= set(header)
    assert {"scoba_max_tasks", "scoba_conflict_threshold", "trial", "frac_late", "step_time_mean_s"} <= set(header)
    assert {r["trial"] for r in table} == set(range(QUICK_TRIALS))
    assert all(0.0 <= r["frac_late"] <= 1.0 and r["planning_steps"] > 0 for r in table)
    png = (out / f"{name}-quick.png").read_bytes()
    assert png.startswith(b"\x89PNG") and 20_000 < len(png) < 1_000_000
    assert (out / f"{name}-quick.svg").read_text().lstrip().startswith("<?xml")
    assert not list(out.glob("**/*.tmp"))


def _mtimes(folder: Path) -> dict[Path, int]:
    return {p: p.stat().st_mtime_ns for p in folder.rglob("*") if p.is_file()}


@pytest.mark.parametrize("name", FIGURES)
def test_resuming_a_finished_sweep_does_no_work(quick, name):
    before = _mtimes(quick / name)
    out = mrta("sweep", name, "--quick", "--out", str(quick / name), "--json")
    assert out.returncode == 0, out.stderr
    done = json.loads(out.stdout)
    assert (done["run"], done["trials_run"], done["cached"], done["written"]) == (0, 0, EXPANSION[name][1], False)
    assert _mtimes(quick / name) == before


def test_an_interrupted_sweep_runs_only_its_missing_cells(quick, tmp_path):
    out = tmp_path / "fig4"
    shutil.copytree(quick / "fig4", out)
    before = rows.read_csv(out / "fig4-quick.csv")
    lost = sorted((out / "cache-quick").glob("*.json"))[:2]
    for path in lost:
        path.unlink()
    done = json.loads(mrta("sweep", "fig4", "--quick", "--out", str(out), "--workers", "1", "--json").stdout)
    assert (done["run"], done["trials_run"], done["cached"]) == (2, 2 * QUICK_TRIALS, EXPANSION["fig4"][1] - 2)
    after = rows.read_csv(out / "fig4-quick.csv")
    same = ("cell", "trial", "packages", "delivered", "frac_late", "wasted_trips", "planning_steps")
    assert [[r[c] for c in same] for r in after] == [[r[c] for c in same] for r in before]


def test_the_efficiency_ratio_is_exactly_one_at_gamma_1(quick):
    sweep = load_sweep("fig5")
    table = rows.read_csv(quick / "fig5" / "fig5-quick.csv")
    series = claims.ratios(claims.SweepView(sweep, table))
    assert len(series) == 4
    for points in series.values():
        assert [gamma for gamma, _, _ in points] == [1, 2, 3, 4, 5]
        gamma1 = points[0][2]
        assert (gamma1.value, gamma1.ci95_low, gamma1.ci95_high) == (1.0, 1.0, 1.0)
        assert all(0.0 < r.value <= 1.2 for _, _, r in points)


def test_efficiency_ratio_and_paired_differences():
    assert efficiency_ratio([10, 12, 8], [10, 12, 8]).value == 1.0
    r = efficiency_ratio([9, 10, 8], [10, 12, 10])
    assert r.value == pytest.approx(27 / 32) and r.ci95_low < r.value < r.ci95_high
    a = [{"trial": t, "seed": 0, "frac_late": x} for t, x in enumerate([0.1, 0.2, 0.3])]
    b = [{"trial": t, "seed": 0, "frac_late": x} for t, x in enumerate([0.2, 0.2, 0.5])]
    assert paired(a, b)["mean"] == pytest.approx(-0.1)
    with pytest.raises(ValueError):
        paired(a, b[:2])


def test_the_report_lists_every_claim(quick):
    path, judged, _ = write_report(quick)
    text = path.read_text()
    assert path == quick / "report.md"
    assert {c.figure for c in judged} == set(FIGURES)
    for rule in RULES:
        assert len([c for c in judged if c.figure == "fig3" and c.ties == rule]) == 12
        assert len([c for c in judged if c.figure == "fig4" and c.ties == rule]) == 4
        assert len([c for c in judged if c.figure == "fig5" and c.ties == rule]) == 4
    for c in judged:
        assert c.holds in ("yes", "partly", "no")
        assert f"| {c.claim} |" in text.replace("\\|", "|")
    for needle in ("two orders of magnitude", "above 0.98", "0.86-0.90", "IBR - SCoBA", "Quick run",
                   "Verdicts by tie rule", "Rank of each policy by tie rule", "| high conflict | random |",
                   "fig3/fig3-quick.png", "fig5/fig5-quick.png"):
        assert needle in text
    out = mrta("report", str(quick))
    assert out.returncode == 0 and f"{len(judged)} claims" in out.stdout
