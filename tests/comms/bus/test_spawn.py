"""Roles forked from the role server: each runs its command line, in a session of its own, with its
diagnostics in its log and the exit status a command would have."""

import os
import signal
import subprocess
import time

import pytest

from comms.bus.spawn import Forked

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
