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
from typing import Protocol

from comms.bus import acl
from comms.faults.plan import FaultPlan
from comms.faults.proxy import FaultProxy


class FaultTarget(Protocol):
    """What a fault plan acts on: a deployment's processes, router and links, by name
    (:class:`comms.deploy.deployment.Deployment`)."""

    logs: Path
    run: str
    mcap: Path

    def spawn(self, role: str, args: list[str], name: str | None = None) -> object:
        """Start process ``name`` (default: the role) running ``role`` with ``args``."""
        ...

    def role_args(self, name: str) -> list[str]:
        """Process ``name``'s arguments as first started."""
        ...

    def signal_role(self, name: str, signum: int) -> None: ...

    def restart_router(self) -> None: ...

    def link(self, hub: int) -> FaultProxy:
        """The proxy on hub ``hub``'s link to its router."""
        ...

    def release_spare(self, spare: str, token: str, role: str) -> None:
        """The waiting process ``spare`` (its liveliness ``token`` up) takes ``role``; back when it is."""
        ...

    def add_segment(self, path: Path) -> None:
        """A recording file that the run's recording continues in."""
        ...


class FaultInjector:
    """Carries out a fault plan as the world's ticks go by (called after each tick it reports)."""

    def __init__(self, deployment: FaultTarget, plan: FaultPlan) -> None:
        self.d = deployment
        self.pending = sorted(((f.at, "do", f) for f in plan.faults), key=lambda x: x[0])
        self.log: list[str] = []
        self._spares: dict[int, tuple[str, int]] = {}  # id of a fault -> the role and number of its spare
        recorders = 0
        for f in sorted(plan.faults, key=lambda f: f.at):
            if f.kind == "kill-hub" and f.until is not None and f.hub is not None:  # a hub kind has a hub
                self._spare(f, acl.hub_role(f.hub), self.d.role_args(acl.hub_role(f.hub)))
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
        args = d.role_args(acl.RECORDER)
        args[args.index("--out") + 1] = str(segment)
        restarted = f.at if f.until is None else f.until
        return args + ["--segment", str(index), "--previous", previous.name,
                       "--gap", f"recorder killed at tick {f.at}, restarted at tick {restarted}: messages in between "
                       "are not recorded"]

    def _release(self, f) -> None:
        """The spare of this fault takes the role: waiting (its spare's token), released, ready (the
        role's token once more)."""
        role, n = self._spares.pop(id(f))
        self.d.release_spare(self._name(role, n), acl.spare_token(role, n), role)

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
            d.signal_role(acl.hub_role(f.hub), signal.SIGKILL)
        elif f.kind == "stall-hub":
            d.signal_role(acl.hub_role(f.hub), signal.SIGSTOP)
        elif f.kind == "restart-router":
            d.restart_router()
        elif f.kind == "restart-recorder":
            d.signal_role(acl.RECORDER, signal.SIGKILL)
            if f.until is None:
                self._restart_recorder(f)
        elif f.kind == "delay-link":
            d.link(f.hub).delay(f.delay_ms / 1000.0)
        elif f.kind == "drop-link":
            d.link(f.hub).blackhole()
        elif f.kind == "cut-link":
            d.link(f.hub).cut()

    def _undo(self, f, tick: int) -> None:
        d = self.d
        self._note(f"end of {f.kind}{f' hub {f.hub}' if f.hub else ''} at tick {tick}")
        if f.kind == "kill-hub":
            self._release(f)
        elif f.kind == "stall-hub":
            d.signal_role(acl.hub_role(f.hub), signal.SIGCONT)
        elif f.kind == "restart-recorder":
            self._restart_recorder(f)
        elif f.kind in ("delay-link", "drop-link", "cut-link"):
            d.link(f.hub).restore()

    def _restart_recorder(self, f) -> None:
        d = self.d
        args = d.role_args(self._name(*self._spares[id(f)]))
        d.add_segment(Path(args[args.index("--out") + 1]))
        self._release(f)
