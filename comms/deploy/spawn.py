"""Roles of ``mrta run`` forked from a role server that has imported, once, what every role imports.

Each role is ``mrta <role> ARGS`` (:func:`comms.deploy.roles.main`). Started as a command, every one of them
would spend most of a second of CPU importing the same modules (numpy, networkx, pydantic, zenoh,
the model), all at once on a machine of few cores; forked from the server it starts with them
imported. The server is multiprocessing's fork server (a fresh interpreter, never a fork of a
process that opened a Zenoh session), started with :data:`ROLE_MODULES` imported; a role forked
from it leaves its process group (``setsid``, as ``start_new_session`` does: a Ctrl-C in the terminal
reaches only ``mrta run``), takes the environment its deployment has when it starts it, and writes its
diagnostics to its log.

The server is started once per process, with that process's environment: a module that reads the
environment at import (``MRTA_KERNELS`` in :mod:`agents.kernels`) reads the server's. ``mrta run``
starts it first thing (:func:`comms.cli.main`), so that it imports while ``mrta run`` itself imports
and reads its configuration.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import signal
import subprocess
import sys
from pathlib import Path

ROLE_MODULES = ["comms.deploy.roles", "comms.bus.session", "comms.bus.world_node", "comms.bus.hub_node",
                "comms.bus.planner_node", "comms.recording.recorder"]
WARM_ARGS = "MRTA_WARM_ARGS"  # the ``mrta run`` arguments (JSON) whose configuration's policy the server warms
_CONTEXT = multiprocessing.get_context("forkserver")


def serve(run_args: list[str] | None = None) -> None:
    """Start the role server (if it is not running): called ahead, it imports while other work goes on.
    With ``run_args`` (``mrta run``'s arguments) it also warms their configuration's policy
    (``comms.deploy.warm``)."""
    from multiprocessing import forkserver

    _CONTEXT.set_forkserver_preload(ROLE_MODULES + (["comms.deploy.warm"] if run_args else []))
    if run_args:  # the server starts with this process's environment
        os.environ[WARM_ARGS] = json.dumps(run_args)
    try:
        forkserver.ensure_running()
    finally:
        os.environ.pop(WARM_ARGS, None)


class Forked:
    """A role forked from the role server: what a deployment uses of a :class:`subprocess.Popen`."""

    def __init__(self, args: list[str], log: Path) -> None:
        serve()
        self._process = _CONTEXT.Process(target=_role, args=(args, str(log), dict(os.environ)),
                                         name=args[0], daemon=True)
        self._process.start()
        assert self._process.pid is not None  # started
        self.pid: int = self._process.pid

    def poll(self) -> int | None:
        return self._process.exitcode

    def wait(self, timeout: float | None = None) -> int:
        self._process.join(timeout)
        code = self._process.exitcode
        if code is None:
            raise subprocess.TimeoutExpired(self._process.name, timeout or 0.0)
        return code

    def send_signal(self, signum: int) -> None:
        if self.poll() is None:  # as Popen: never a signal to a process that may be gone
            os.kill(self.pid, signum)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


def _role(args: list[str], log: str, env: dict[str, str]) -> None:
    """In the forked process: ``mrta ARGS``, stdout to nowhere, stderr to the log."""
    os.setsid()
    os.environ.clear()
    os.environ.update(env)
    null = os.open(os.devnull, os.O_RDWR)
    out = os.open(log, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    for fd, to in ((0, null), (1, null), (2, out)):
        os.dup2(to, fd)
    os.close(null)
    os.close(out)
    failed = getattr(sys.modules.get("comms.deploy.warm"), "failed", None)
    if failed:
        print(f"role server: warming the run's policy failed: {failed}", file=sys.stderr, flush=True)
    from comms.deploy.roles import main

    sys.exit(main(args))
