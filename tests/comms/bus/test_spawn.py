"""Roles forked from the role server: each runs its command line, in a session of its own, with its
diagnostics in its log and the exit status a command would have; the server warms the run's policy."""

import os
import signal
import subprocess
import sys
import time

import pytest

from agents.registry import load_config as load
from comms.bus.spawn import WARM_CONFIG, Forked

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


def _warm_in_a_fresh_process(tmp_path, text: str) -> subprocess.CompletedProcess:
    config = tmp_path / "config.json"
    config.write_text(text)
    env = {**os.environ, WARM_CONFIG: str(config)}
    env.pop("MRTA_KERNELS", None)
    return subprocess.run([sys.executable, "-c", "import sys, comms.bus.warm; print('numba' in sys.modules)"],
                          env=env, capture_output=True, text=True, timeout=120)


def test_the_server_warms_the_runs_policy_and_survives_a_failing_one(tmp_path):
    pytest.importorskip("numba")
    large = load(depots=10, drones=100).model_dump_json()  # a large turn: the compiled kernels
    done = _warm_in_a_fresh_process(tmp_path, large)
    assert (done.returncode, done.stdout.strip()) == (0, "True"), done.stderr
    done = _warm_in_a_fresh_process(tmp_path, "{not a configuration")
    assert (done.returncode, done.stdout.strip()) == (0, "False"), done.stderr
