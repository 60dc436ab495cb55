"""Policies from outside the package: by path and by entry point wherever a policy is chosen, the bad
inputs (one line naming the policy, exit status 2), and ``mrta check-policy``."""

import json
import os
import subprocess
import sys

import pytest

from agents import registry
from comms import cli
from comms.experiments.sweep import SweepError, load_sweep

PLUGIN = '''
import numpy as np

from agents.policy import IDLE


class First:
    """Each idle drone takes the first package it can make in time that nobody it observes chose."""

    name, max_rounds, plans_for_peers, global_view = "first", 1, False, False

    def respond(self, view):
        free = (~view.claimed).copy()
        x = np.full(len(view.drones), IDLE)
        for i in range(len(x)):
            ok = np.flatnonzero(free & (view.p[i] > 0))
            if len(ok):
                x[i] = ok[0]
                free[ok[0]] = False
        return x


class Raises(First):
    def respond(self, view):
        if view.hubs[0] == 3:
            raise RuntimeError("boom")
        return super().respond(view)


class Invalid(First):
    def respond(self, view):
        return np.full(len(view.drones), len(view.tasks))


class NoRespond:
    name, max_rounds, plans_for_peers, global_view = "no-respond", 1, False, False


class ZeroRounds(First):
    max_rounds = 0
'''


@pytest.fixture
def plugin(tmp_path, monkeypatch):
    """A module outside the package, importable here and in child processes, and a distribution
    naming its policy in the entry-point group mrta.policies."""
    (tmp_path / "my_policies.py").write_text(PLUGIN)
    (tmp_path / "broken_policies.py").write_text("raise ImportError('this plugin is broken')\n")
    info = tmp_path / "my_policies-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: my-policies\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[mrta.policies]\nfirst = my_policies:First\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(tmp_path), os.environ.get("PYTHONPATH", "")]))
    yield tmp_path
    for name in ("my_policies", "broken_policies"):
        sys.modules.pop(name, None)
    registry._LOADED.clear()


def _main(capsys, *argv):
    code = cli.main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_a_path_and_an_entry_point_run_and_give_the_same_episodes(plugin, capsys):
    assert "first" in registry.names() and "first" not in registry.POLICIES
    runs = {}
    for policy in ("my_policies:First", "first"):
        code, out, err = _main(capsys, "simulate", "--policy", policy, "--horizon", "40", "--trials", "2",
                               "--workers", "1", "--json", "--per-package")
        assert code == 0, err
        runs[policy] = json.loads(out)
        assert runs[policy]["policy"] == policy
    assert runs["first"]["outcomes"] == runs["my_policies:First"]["outcomes"]
    assert runs["first"]["delivered_mean"] > 0
    help_text = subprocess.run([sys.executable, "-m", "comms.cli", "simulate", "--help"], capture_output=True,
                               text=True, timeout=60).stdout
    assert "{ibr,edd,hungarian,scoba,first}|MODULE:NAME" in help_text


def test_compare_and_sweep_files_take_a_path(plugin, capsys, tmp_path):
    code, out, err = _main(capsys, "compare", "--policies", "ibr,my_policies:First", "--horizon", "40",
                           "--trials", "2", "--workers", "1", "--json")
    assert code == 0, err
    data = json.loads(out)
    assert set(data["policies"]) == {"ibr", "my_policies:First"}
    assert "ibr-my_policies:First" in data["paired_frac_late_difference"]
    sweep = tmp_path / "mine.toml"
    text = ('name = "mine"\ntitle = "t"\nfigure = "late-and-time"\ntrials = 2\nseed = 0\n'
            'policies = ["ibr", "{}"]\n[[panels]]\nname = "p"\ntitle = "p"\nparameter = "p_new"\nvalues = [0.5]\n')
    assert {c.policy for c in load_sweep_text(sweep, text.format("my_policies:First"))} == {"ibr", "my_policies:First"}
    with pytest.raises(SweepError, match="policy nosuch_module:X: cannot import nosuch_module"):
        load_sweep_text(sweep, text.format("nosuch_module:X"))


def load_sweep_text(path, text):
    from comms.experiments.sweep import cells

    path.write_text(text)
    return cells(load_sweep(str(path)))


@pytest.mark.parametrize("policy,says", [
    ("broken_policies:Policy", "policy broken_policies:Policy: cannot import broken_policies: ImportError: this plugin is broken"),
    ("my_policies:Missing", "policy my_policies:Missing: my_policies has no attribute 'Missing'"),
    ("my_policies:NoRespond", "policy my_policies:NoRespond: does not implement the policy protocol: has no method respond"),
    ("my_policies:ZeroRounds", "policy my_policies:ZeroRounds: does not implement the policy protocol: max_rounds must be at least 1"),
    ("my_policies", "unknown policy 'my_policies'"),
])
def test_a_policy_that_cannot_be_loaded_is_one_line_and_status_2(plugin, capsys, policy, says):
    for command in ("simulate", "compare", "check-policy"):
        argv = {"simulate": ["simulate", "--policy", policy], "compare": ["compare", "--policies", f"ibr,{policy}"],
                "check-policy": ["check-policy", policy]}[command]
        with pytest.raises(SystemExit) as e:  # argparse (simulate, check-policy) or the loader (compare)
            code, _, err = _main(capsys, *argv)
            raise SystemExit(code)
        err = capsys.readouterr().err or err
        assert e.value.code == 2 and says in err and len(err.strip().splitlines()) == 1, (command, err)


@pytest.mark.parametrize("policy,says", [
    ("my_policies:Raises", "policy my_policies:Raises: respond raised RuntimeError at t=0: boom"),
    ("my_policies:Invalid", "policy my_policies:Invalid: at t=0 chose column"),
])
def test_a_policy_that_fails_during_a_run_is_one_line_and_status_2(plugin, capsys, policy, says):
    code, out, err = _main(capsys, "simulate", "--policy", policy, "--horizon", "20", "--workers", "1")
    assert code == 2 and out == "" and err.startswith("mrta simulate: error: " + says), err
    assert len(err.strip().splitlines()) == 1


@pytest.mark.timeout(120)
def test_a_deployed_hub_whose_policy_fails_is_taken_out_and_the_run_completes(plugin, capsys, tmp_path):
    code, out, err = _main(capsys, "run", "--policy", "my_policies:Raises", "--horizon", "20", "--arrivals-until", "10",
                           "--logs", str(tmp_path / "logs"), "--json", "--per-package")
    assert code == 2
    data = json.loads(out)
    assert data["faulty_hubs"] == {"3": "policy my_policies:Raises: respond raised RuntimeError at t=0: boom"}
    assert data["trials"] == 1 and len(data["outcomes"][0]) == data["tasks_mean"]
    assert err.strip().splitlines()[-1] == ("mrta run: hub 3 was taken out of the run: policy my_policies:Raises: "
                                            "respond raised RuntimeError at t=0: boom")


@pytest.mark.timeout(150)
def test_check_policy_on_the_shipped_example_passes_every_check(capsys):
    code, out, err = _main(capsys, "check-policy", "agents.examples.nearest:Nearest", "--trials", "2", "--json")
    assert code == 0, err
    data = json.loads(out)
    assert data["passed"] and [c["check"] for c in data["checks"]] == [
        "protocol", "deterministic", "legal", "settles", "deployed", "centralised"]
    # it does not declare settles (its drones take packages in row order)
    assert all(c["passed"] is (None if c["check"] == "settles" else True) for c in data["checks"]), data["checks"]
    assert data["step_time_mean_s"] > 0 and data["ibr_step_time_mean_s"] > 0
    assert data["step_time_ratio_to_ibr"] == pytest.approx(data["step_time_mean_s"] / data["ibr_step_time_mean_s"])


def test_check_policy_reports_what_fails_with_status_1(plugin, capsys):
    code, out, err = _main(capsys, "check-policy", "my_policies:Invalid", "--no-deploy", "--trials", "1")
    assert code == 1, err
    lines = {line.split()[0].rstrip(":"): line for line in out.splitlines()[1:]}
    assert "FAIL" in lines["protocol"] and "chose column" in lines["protocol"]
    assert "FAIL" in lines["only"] and "at t=0 chose column" in lines["only"]
    assert "not measured (policy my_policies:Invalid: at t=0 chose column" in lines["time"]
    assert out.splitlines()[-1].strip() == "some checks FAILED"
