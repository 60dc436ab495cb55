"""``mrta run``: the whole system as separate processes on a real Zenoh router.

It makes a run id and a folder ``logs/<run>/`` (credentials readable by the owner only, the router's
configuration with the ACL derived from the graph, each role's log), then starts the router, the
recorder, one process per hub (and, for a global-view policy, the fleet planner) and the world, each
with its own credentials. The world prints its results; the recorder writes ``logs/<run>.mcap``.
Every process is stopped at the end, on failure and on Ctrl-C (children run in their own session,
so the terminal's Ctrl-C reaches only this process, which then stops them in order: the recorder
last before the router, so that it can finish its file).

With ``tls`` every link is mutual TLS with the run's own CA (``comms.bus.tls``). With ``sites`` > 1
there is one router per site (the hubs split over the sites in blocks of consecutive numbers; the
world, recorder and planner at site 1), each router of site k > 1 linked to site 1's router; every
router enforces the whole ACL (see ``comms.acl``). ``hosts`` places roles elsewhere than this
network namespace (a command prefix per role, e.g. ``ip netns exec NS``) and routers on addresses
other than loopback.
"""

from __future__ import annotations

import os
import secrets
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from agents.registry import spec
from comms.bus import acl, wire
from comms.bus.private import private_dir, private_write
from comms.bus.tls import make_run_pki
from comms.bus.wire import Keys
from comms.faults.injector import FaultInjector
from comms.faults.plan import FaultPlan
from comms.faults.proxy import FaultProxy
from world.config import SimulationConfig

if TYPE_CHECKING:
    from comms.bus.live import LiveView

STOP_TIMEOUT = 10.0


class DeployError(RuntimeError):
    """A role failed to start or the run failed; the message names the role and its log."""


@dataclass
class Process:
    role: str
    popen: subprocess.Popen
    log: Path
    lines: list[str] = field(default_factory=list)
    _reader: threading.Thread | None = None

    def follow(self, on_line=None) -> None:
        stdout = self.popen.stdout
        assert stdout is not None  # spawned with stdout=PIPE

        def read() -> None:
            for line in stdout:
                line = line.rstrip("\n")
                self.lines.append(line)
                if on_line is not None:
                    on_line(line)

        self._reader = threading.Thread(target=read, name=f"{self.role}-stdout", daemon=True)
        self._reader.start()

    def wait_line(self, prefix: str, timeout: float) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for line in self.lines:
                if line.startswith(prefix):
                    return line
            if self.popen.poll() is not None:
                break
            time.sleep(0.02)
        raise DeployError(f"{self.role} did not start (see {self.log}): {self.tail()}")

    def tail(self) -> str:
        try:
            return " | ".join(self.log.read_text().strip().splitlines()[-3:])
        except OSError:
            return ""


@dataclass(frozen=True)
class Hosts:
    """Where roles run: a command prefix per role (none: here) and the address each site's router
    listens on (none: 127.0.0.1)."""

    prefix: dict[str, list[str]] = field(default_factory=dict)
    routers: dict[int, str] = field(default_factory=dict)


def new_run_id() -> str:
    return time.strftime("%Y%m%d-%H%M%S") + "-" + secrets.token_hex(3)


@dataclass
class Deployment:
    config: SimulationConfig
    logs: Path = Path("logs")
    round_timeout: float = 10.0
    start_timeout: float = 60.0
    realtime: float | None = None
    live_port: int | None = None  # serve the map topics on a Foxglove WebSocket server on this port
    faults: FaultPlan | None = None
    viz: bool = True  # the world publishes the map topics (GeoJSON per tick)
    tls: bool = False
    sites: int = 1
    hosts: Hosts = field(default_factory=Hosts)
    attach: Callable[[Deployment], None] | None = None  # once the routers listen, before any role starts
    run: str = field(default_factory=new_run_id)
    processes: dict[str, Process] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.keys = Keys(self.run)
        self.folder = self.logs / self.run
        self.mcap = self.logs / f"{self.run}.mcap"
        self.graph = self.config.comm_schedule()
        self.hubs = list(self.graph.hubs)
        self.planner = spec(self.config.policy).global_view
        if not 1 <= self.sites <= len(self.hubs):
            raise ValueError(f"sites must be 1..{len(self.hubs)} (one hub at least per site), not {self.sites}")
        if self.sites > 1 and not self.tls:
            raise ValueError("sites need TLS: routers know each other only by their certificates")
        self.routers = [acl.router_name(k) for k in range(1, self.sites + 1)]

    def site(self, hub: int) -> int:
        """Hubs in blocks of consecutive numbers, one block per site."""
        return 1 + self.hubs.index(hub) * self.sites // len(self.hubs)

    def _spawn(self, role: str, args: list[str]) -> Process:
        log = self.folder / f"{role}.log"
        self._args[role] = args
        popen = subprocess.Popen(
            [*self.hosts.prefix.get(role, []), sys.executable, "-m", "comms.cli", *args],
            stdout=subprocess.PIPE, stderr=open(log, "a"),
            stdin=subprocess.DEVNULL, text=True, start_new_session=True, env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        proc = self.processes[role] = Process(role, popen, log)
        return proc

    def _connection(self, role: str, via: str | None = None) -> list[str]:
        args = ["--connect", via or self.locator, "--credentials", str(self.credentials[role]), "--run", self.run]
        if self.tls:
            files = self.tls_files[role]
            args += ["--tls-ca", str(files.ca), "--tls-cert", str(files.cert), "--tls-key", str(files.key)]
        return args

    def _start_routers(self) -> None:
        """Site 1's router, then each other site's, linked to it; ``locators[k]``: where site k's is."""
        self.locators: dict[int, str] = {}
        for k, name in enumerate(self.routers, start=1):
            address = self.hosts.routers.get(k, "127.0.0.1")
            conf = acl.router_config(
                self.graph, self.keys, self.credentials["users"], planner=self.planner,
                listen=f"{'tls' if self.tls else 'tcp'}/{address}:0", tls=self.tls_files.get(name),
                peers=[r for r in self.routers if r != name], connect=[self.locators[1]] if k > 1 else [],
                login=acl.read_credentials(self.credentials[name]) if k > 1 else None)
            path = private_write(self.folder / f"{name}.json5", acl.dumps(conf))
            router = self._spawn(name, ["router", "--zenoh-config", str(path), "--run", self.run])
            router.follow()
            self.locators[k] = router.wait_line("router: listening on", self.start_timeout).split()[-1]
        self.locator = self.locators[1]

    def start(self) -> None:
        self._args: dict[str, list[str]] = {}
        self.proxies: dict[int, FaultProxy] = {}
        self.segments = [self.mcap]
        private_dir(self.folder)
        names = acl.roles(self.hubs, planner=self.planner)
        self.credentials = acl.Credentials.generate(names + self.routers[1:]).write(self.folder / "credentials")
        self.tls_files = {}
        if self.tls:
            addresses = {name: [self.hosts.routers[k]] if k in self.hosts.routers else ["localhost", "127.0.0.1"]
                         for k, name in enumerate(self.routers, start=1)}
            self.tls_files = make_run_pki(self.folder / "credentials", self.run, names, addresses)
        settings = private_write(self.folder / "config.json", self.config.model_dump_json(indent=2))

        self._start_routers()
        if self.attach is not None:
            self.attach(self)
        router_conf = self.folder / "router.json5"

        recorder = self._spawn("recorder", ["record", *self._connection(acl.RECORDER), "--out", str(self.mcap),
                                            "--router-config", str(router_conf)])
        recorder.follow()
        for h in sorted(self.faults.proxied_hubs()) if self.faults else ():
            host, port = self.locators[self.site(h)].split("/", 1)[1].rsplit(":", 1)
            self.proxies[h] = FaultProxy((host, int(port))).start()
        for h in self.hubs:
            scheme = self.locator.split("/", 1)[0]  # the proxy relays bytes: TLS passes through it
            via = (self.proxies[h].endpoint.replace("tcp/", f"{scheme}/", 1)
                   if h in self.proxies else self.locators[self.site(h)])
            self._spawn(acl.hub_role(h), ["hub", "--hub", str(h), *self._connection(acl.hub_role(h), via),
                                          "--sim-config", str(settings)]).follow()
        if self.planner:
            self._spawn(acl.PLANNER,
                        ["planner", *self._connection(acl.PLANNER), "--sim-config", str(settings)]).follow()
        recorder.wait_line("recorder: writing", self.start_timeout)
        wait_for = [acl.RECORDER] + ([acl.PLANNER] if self.planner else [])
        world_args = ["world", *self._connection(acl.WORLD), "--sim-config", str(settings),
                      "--wait-for", ",".join(wait_for), "--round-timeout", str(self.round_timeout),
                      "--start-timeout", str(self.start_timeout)]
        if self.realtime:
            world_args += ["--realtime", str(self.realtime)]
        if not self.viz:
            world_args.append("--no-viz")
        if self.live_port is not None:
            # opened after every spawn: no fork once a Zenoh session exists in this process
            from comms.bus.live import LiveView

            creds = acl.read_credentials(self.credentials[acl.WATCHER])
            self.live = LiveView(acl.client_config([self.locator], creds, self.tls_files.get(acl.WATCHER)),
                                 self.keys, self.live_port)
        self._spawn(acl.WORLD, world_args)

    def results(self, on_progress=None) -> list[wire.ResultsMsg]:
        """Wait for the world to finish; its results, one per trial."""
        world = self.processes[acl.WORLD]
        out: list[wire.ResultsMsg] = []

        injector = FaultInjector(self, self.faults) if self.faults else None

        def line(text: str) -> None:
            if text.startswith("{"):
                out.append(wire.ResultsMsg.model_validate_json(text))
            elif text.startswith("tick "):
                _, trial, t = text.split()
                if injector is not None:
                    injector.after_tick(int(trial) * self.config.horizon + int(t))
                if on_progress is not None:
                    on_progress(int(trial), int(t))

        world.follow(line)
        code = world.popen.wait()
        if world._reader is not None:  # set by follow
            world._reader.join(5.0)
        if code != 0 or len(out) != self.config.trials:
            raise DeployError(f"the world exited with status {code} after {len(out)} of {self.config.trials} "
                              f"trial(s) (see {world.log}): {world.tail()}")
        return out

    live: LiveView | None = None

    def stop(self) -> None:
        """Stop every process: hubs, planner and world first, then the recorder, then the router."""
        if self.live is not None:
            self.live.close()
            self.live = None
        for proxy in getattr(self, "proxies", {}).values():
            proxy.stop()
        for p in self.processes.values():
            if p.popen.poll() is None:
                p.popen.send_signal(signal.SIGCONT)  # a stalled process cannot handle SIGTERM
        routers = getattr(self, "routers", ["router"])[::-1]
        order = [r for r in self.processes if r != acl.RECORDER and r not in routers]
        for group in (order, [acl.RECORDER], routers):
            procs = [self.processes[r] for r in group if r in self.processes]
            for p in procs:
                if p.popen.poll() is None:
                    p.popen.send_signal(signal.SIGTERM)
            deadline = time.monotonic() + STOP_TIMEOUT
            for p in procs:
                try:
                    p.popen.wait(max(deadline - time.monotonic(), 0.1))
                except subprocess.TimeoutExpired:
                    p.popen.kill()
                    p.popen.wait()
            for p in procs:
                if p.popen.stdout:
                    p.popen.stdout.close()

    def respawn(self, role: str, args: list[str] | None = None) -> Process:
        """Start a role again (after a fault), with the same arguments unless given others."""
        proc = self._spawn(role, args or self._args[role])
        proc.follow()
        return proc

    def __enter__(self) -> Deployment:
        try:
            self.start()
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

