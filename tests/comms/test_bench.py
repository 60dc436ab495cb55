"""mrta bench: every speed figure is a ratio of two sides measured in the same repeats; figures
recorded on another day are labelled and divided into nothing. (Checks the arithmetic and the
labels, never a speed.)"""

import json
import sys

from comms import bench
from comms.cli import main


def test_ratios_are_of_the_same_repeats(capsys):
    command = f"{sys.executable} -c \"import json; print(json.dumps({{'step_mean_s': 0.001, 'n': {{trials}}}}))\""
    assert bench.main(trials=1, policies=["ibr", "edd"], as_json=True, configs=((5, 15),), repeats=2,
                      reference_cmd=command) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["policy"] for r in rows] == ["ibr", "edd"]
    for r in rows:
        runs = r["runs"]
        assert len(runs["project"]) == len(runs["reference"]) == 2
        ratios = sorted(o["wall_per_trial_s"] / p["wall_per_trial_s"] for o, p in zip(runs["reference"], runs["project"]))
        assert (r["reference"]["wall_ratio"]["min"], r["reference"]["wall_ratio"]["max"]) == (ratios[0], ratios[-1])
        steps = [0.001 / p["step_mean_s"] for p in runs["project"]]
        assert abs(r["reference"]["step_ratio"]["median"] - sorted(steps)[0] / 2 - sorted(steps)[1] / 2) < 1e-9
        assert r["recorded"]["source"].startswith("recorded, not measured in this run")
        assert not any(k.startswith("speedup") for k in r)
    assert "plain" in rows[0] and "plain" not in rows[1]  # the plain loop is IBR's baseline only


def test_medians_are_of_the_busy_steps(capsys):
    """A step at which no hub can plan counts 0 in the means (most steps: their median is 0); the
    medians, and a global-view policy's against IBR's, are of the steps at which some hub took a turn."""
    assert bench.main(trials=1, policies=["ibr", "scoba"], as_json=True, configs=((5, 15),), repeats=1) == 0
    ibr, scoba = json.loads(capsys.readouterr().out)
    assert ibr["step_median_s"]["median"] == 0.0 and 0.0 < ibr["busy_steps"] < 1.0
    assert ibr["busy_step_median_s"]["median"] > 0.0
    assert scoba["step_median_over_ibr"] == (scoba["busy_step_median_s"]["median"]
                                             / ibr["busy_step_median_s"]["median"])


def test_text_labels_recorded_figures(capsys):
    assert bench.main(trials=1, policies=["ibr"], configs=((5, 15),), repeats=1) == 0
    out = capsys.readouterr().out
    assert "beside the plain loop of the same model" in out
    assert "recorded, not measured in this run" in out


def test_bad_flags_are_one_line_and_status_2(capsys):
    for argv in (["bench", "--configs", "5/x"], ["bench", "--configs", "7/15"], ["bench", "--repeats", "0"],
                 ["bench", "--policies", "nope"]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("mrta bench: error:")


def test_the_deployment_bench_takes_its_configs_policies_and_repeats(capsys):
    """``--deploy`` runs what it is asked, interleaved: one row per configuration, policy and map topics
    on or off, each with its repeats, medians among them, the same outcomes as in-process."""
    assert main(["bench", "--deploy", "--configs", "5/10", "--repeats", "2", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [(r["depots"], r["drones"], r["policy"], r["viz"]) for r in rows] == [(5, 10, "ibr", True),
                                                                                 (5, 10, "ibr", False)]
    for r in rows:
        assert r["same_outcomes"] and r["repeats"] == len(r["runs"]) == 2 and r["ticks"] == 200
        for key in ("deploy_ticks_per_s", "run_s", "load"):
            values = sorted(m[key] for m in r["runs"])
            assert (r[key]["min"], r[key]["max"]) == (values[0], values[-1])
            assert r[key]["median"] == (values[0] + values[1]) / 2
        assert all(m["run_s"] > 200 / m["deploy_ticks_per_s"] for m in r["runs"])  # start-up included
