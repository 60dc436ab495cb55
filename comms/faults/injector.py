"""Carrying out a fault plan during ``mrta run``: kill, stall or restart roles and slow, drop or cut a
hub's link, at the ticks the plan names (the world's progress, its commits as the deployment hears
them on the bus, drives it).

A role the plan restarts (a killed hub's ``until``, a restarted recorder) is started ahead, when the
plan begins, as a spare that loads everything, connects and waits (``--wait-release``), holding a
spare's liveliness token; at the planned tick it is released and takes the role at once (its role's
token says when). Started only then, it would spend seconds on Python's start on a loaded machine
while the run goes on, and might come back after the run has ended."""

from __future__ import annotations

import signal
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from comms.bus import acl
from comms.faults.plan import FaultPlan

if TYPE_CHECKING:
    from comms.bus.deploy import Deployment


class FaultInjector:
    """Carries out a fault plan as the world's ticks go by (called after each tick it reports)."""

    def __init__(self, deployment: Deployment, plan: FaultPlan) -> None:
        self.d = deployment
        self.pending = sorted(((f.at, "do", f) for f in plan.faults), key=lambda x: x[0])
        self.log: list[str] = []
        self._spares: dict[int, tuple[str, int]] = {}  # id of a fault -> the role and number of its spare
        recorders = 0
        for f in sorted(plan.faults, key=lambda f: f.at):
            if f.kind == "kill-hub" and f.until is not None and f.hub is not None:  # a hub kind has a hub
                self._spare(f, acl.hub_role(f.hub), list(self.d.commands[acl.hub_role(f.hub)]))
            elif f.kind == "restart-recorder":
                recorders += 1
                self._spare(f, acl.RECORDER, self._recorder_args(recorders, f))

    def _spare(self, f, role: str, args: list[str]) -> None:
        n = len(self._spares)
        self.d.spawn(role, args + ["--wait-release", str(n)], name=self._name(role, n))
        self._spares[id(f)] = (role, n)

    @staticmethod
    def _name(role: str, n: int) -> str:
        return f"{role}.spare{n}"

    def _recorder_args(self, index: int, f) -> list[str]:
        d = self.d
        segment = d.logs / f"{d.run}.seg{index}.mcap"
        previous = d.mcap if index == 1 else d.logs / f"{d.run}.seg{index - 1}.mcap"
        args = list(d.commands[acl.RECORDER])
        args[args.index("--out") + 1] = str(segment)
        restarted = f.at if f.until is None else f.until
        return args + ["--segment", str(index), "--previous", previous.name,
                       "--gap", f"recorder killed at tick {f.at}, restarted at tick {restarted}: messages in between "
                       "are not recorded"]

    def _release(self, f) -> None:
        """The spare of this fault takes the role: waiting (its spare's token), released, ready (the
        role's token once more)."""
        d = self.d
        assert d.watcher is not None
        role, n = self._spares.pop(id(f))
        spare = d.processes[self._name(role, n)]
        d.wait_alive({acl.spare_token(role, n): (1, spare)})
        before = d.watcher.appeared(role)
        spare.popen.send_signal(signal.SIGUSR1)
        d.processes[role] = d.processes.pop(spare.role)  # in the deployment's processes at every moment
        d.wait_alive({role: (before + 1, spare)})

    def after_tick(self, tick: int) -> None:
        while self.pending and self.pending[0][0] <= tick + 1:
            _, phase, fault = self.pending.pop(0)
            getattr(self, f"_{phase}")(fault, tick + 1)
            if phase == "do" and fault.until is not None:
                self.pending.append((fault.until, "undo", fault))
                self.pending.sort(key=lambda x: x[0])

    def _note(self, text: str) -> None:
        self.log.append(text)
        print(f"mrta run: fault: {text}", file=sys.stderr, flush=True)

    def _do(self, f, tick: int) -> None:
        d = self.d
        self._note(f"{f.kind}{f' hub {f.hub}' if f.hub else ''} at tick {tick}")
        if f.kind == "kill-hub":
            d.processes[acl.hub_role(f.hub)].popen.kill()
        elif f.kind == "stall-hub":
            d.processes[acl.hub_role(f.hub)].popen.send_signal(signal.SIGSTOP)
        elif f.kind == "restart-router":
            d.restart_router()
        elif f.kind == "restart-recorder":
            d.processes[acl.RECORDER].popen.kill()
            if f.until is None:
                self._restart_recorder(f)
        elif f.kind == "delay-link":
            d.proxies[f.hub].delay(f.delay_ms / 1000.0)
        elif f.kind == "drop-link":
            d.proxies[f.hub].blackhole()
        elif f.kind == "cut-link":
            d.proxies[f.hub].cut()

    def _undo(self, f, tick: int) -> None:
        d = self.d
        self._note(f"end of {f.kind}{f' hub {f.hub}' if f.hub else ''} at tick {tick}")
        if f.kind == "kill-hub":
            self._release(f)
        elif f.kind == "stall-hub":
            d.processes[acl.hub_role(f.hub)].popen.send_signal(signal.SIGCONT)
        elif f.kind == "restart-recorder":
            self._restart_recorder(f)
        elif f.kind in ("delay-link", "drop-link", "cut-link"):
            d.proxies[f.hub].restore()

    def _restart_recorder(self, f) -> None:
        d = self.d
        args = d.commands[self._name(*self._spares[id(f)])]
        d.segments.append(Path(args[args.index("--out") + 1]))
        self._release(f)
