"""Roles forked from the role server: each runs its command line, in a session of its own, with its
diagnostics in its log and the exit status a command would have; the server warms the run's policy."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from comms.deploy.spawn import WARM_ARGS, Forked

pytestmark = pytest.mark.timeout(120)


def test_a_forked_role_runs_its_command_and_logs_its_error(tmp_path):
    log = tmp_path / "hub9.log"
    role = Forked(["hub", "--hub", "9", "--run", "r"], log)  # 5 depots by default: no hub 9
    assert role.wait(60) == 2  # a usage error, as the command's
    assert "hub 9 does not exist" in log.read_text()


def test_a_forked_role_has_its_own_session_and_the_exit_status_of_a_command(tmp_path):
    role = Forked(["router", "--run", "r"], tmp_path / "router.log")
    try:
        with pytest.raises(subprocess.TimeoutExpired):
            role.wait(0.5)  # a router runs until it is stopped
        deadline = time.monotonic() + 30
        while os.getsid(role.pid) != role.pid and time.monotonic() < deadline:
            time.sleep(0.05)
        assert os.getsid(role.pid) == role.pid != os.getsid(0)  # a Ctrl-C in the terminal does not reach it
        role.send_signal(signal.SIGTERM)
        assert role.wait(30) == 0
    finally:
        role.kill()
    other = Forked(["router", "--run", "r"], tmp_path / "other.log")
    other.kill()
    assert other.wait(30) == -signal.SIGKILL
    other.send_signal(signal.SIGTERM)  # gone: no signal to whatever has its number now


def _warm_in_a_fresh_process(tmp_path, *run_args: str) -> subprocess.CompletedProcess:
    (tmp_path / "failing_policy.py").write_text(FAILING)
    env = {**os.environ, WARM_ARGS: json.dumps(["run", *run_args]),
           "PYTHONPATH": os.pathsep.join([str(tmp_path), os.environ.get("PYTHONPATH", "")])}
    env.pop("MRTA_KERNELS", None)
    script = "import sys, comms.deploy.warm as w; print('numba' in sys.modules, w.failed)"
    return subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=120)


FAILING = """
import numpy as np


class Fails:
    name, max_rounds, plans_for_peers, global_view = "fails", 1, False, False

    def respond(self, view):
        raise RuntimeError("boom")
"""


def test_the_server_warms_the_runs_policy_from_its_arguments(tmp_path):
    pytest.importorskip("numba")
    # a large turn under IBR's welfare at-least-one: the compiled kernels (welfare max takes ranked scans)
    done = _warm_in_a_fresh_process(tmp_path, "--depots", "10", "--drones", "100", "--welfare", "at-least-one")
    assert (done.returncode, done.stdout.strip(), done.stderr) == (0, "True None", "")
    done = _warm_in_a_fresh_process(tmp_path, "--depots", "10", "--drones", "100")
    assert (done.returncode, done.stdout.strip(), done.stderr) == (0, "False None", "")


def test_the_server_says_nothing_of_arguments_mrta_run_refuses(tmp_path):
    for args in (["--depots", "zero"], ["--config", str(tmp_path / "missing.toml")], ["--no-such-flag"]):
        done = _warm_in_a_fresh_process(tmp_path, *args)
        assert (done.returncode, done.stdout.strip(), done.stderr) == (0, "False None", ""), args


def test_the_server_survives_a_failing_policy_and_every_forked_role_logs_what_failed(tmp_path):
    done = _warm_in_a_fresh_process(tmp_path, "--policy", "failing_policy:Fails")
    assert done.returncode == 0, done.stderr
    assert "boom" in done.stdout and not done.stdout.endswith("None\n")
    log = tmp_path / "hub9.log"
    script = (f"from comms.deploy.spawn import serve, Forked; serve({['run', '--policy', 'failing_policy:Fails']!r}); "
              f"print(Forked(['hub', '--hub', '9', '--run', 'r'], {str(log)!r}).wait(60))")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), os.environ.get("PYTHONPATH", "")])}
    done = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=120)
    assert done.stdout.strip() == "2", done.stderr  # the role itself fails as it would have
    first = log.read_text().splitlines()[0]
    assert first.startswith("role server: warming the run's policy failed: PolicyError") and "boom" in first


def test_mrta_run_starts_the_role_server_before_it_imports_the_model():
    """So that the server imports what the roles use while mrta run imports what it uses."""
    script = ("import sys, comms.deploy.spawn as spawn; "
              "spawn.serve = lambda args: sys.exit(print('agents.registry' in sys.modules, args)); "
              "from comms.cli import main; main(['run', '--trials', '1'])")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert done.stdout.strip() == "False ['run', '--trials', '1']", done.stderr
