"""``mrta run``: the whole system as separate processes on a real Zenoh router.

It makes a run id and a folder ``logs/<run>/`` (credentials readable by the owner only, the router's
configuration with the ACL derived from the graph, each role's log), then starts the router and, all
at once, the recorder, one process per hub (and, for a global-view policy, the fleet planner), and the
world, each with its own credentials; the recorder writes ``logs/<run>.mcap``. It learns what they do
on the bus itself, as the watcher role (``comms.bus.live``): each router's port from the router's
admin space (asked over the router's local Unix socket), each role's start from its liveliness token,
the world's progress from its commits and the results from the results it publishes; it reads no
child's output (their diagnostics go to their logs).
The routers start as commands of their own (they import little, and the others wait for their
ports); every other role here is forked from the role server (``comms.deploy.spawn``), which imports what
the roles import while the routers start; a role run elsewhere (``hosts``) is a command.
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
import queue
import secrets
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import zenoh

from agents.registry import spec
from comms.bus import acl, wire
from comms.bus.live import LiveView, Watcher
from comms.bus.private import private_dir, private_write
from comms.bus.router import locators
from comms.bus.tls import UNIX_SOCKET, TlsFiles, make_run_pki
from comms.bus.wire import Keys
from comms.deploy.injector import FaultInjector
from comms.deploy.spawn import Forked, serve
from comms.faults.plan import FaultPlan
from comms.faults.proxy import FaultProxy
from world.config import SimulationConfig

if TYPE_CHECKING:
    from comms.bus.live import LiveView

STOP_TIMEOUT = 10.0
RESULTS_GRACE = 5.0  # seconds to wait, once the world has exited, for results still on their way


class DeployError(RuntimeError):
    """A role failed to start or the run failed; the message names the role and its log."""


@dataclass(frozen=True)
class Process:
    role: str
    popen: subprocess.Popen | Forked
    log: Path

    def tail(self) -> str:
        try:
            return " | ".join(self.log.read_text().strip().splitlines()[-3:])
        except OSError:
            return ""


@dataclass(frozen=True)
class Hosts:
    """Where roles run: a command prefix per role (none: here; a prefix must keep this machine's
    files, e.g. ``ip netns exec NS``) and the address each site's router listens on (none: 127.0.0.1)."""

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
        self.processes: dict[str, Process] = {}
        self.commands: dict[str, list[str]] = {}  # each role's arguments as first started
        self.credentials: dict[str, Path] = {}
        self.tls_files: dict[str, TlsFiles] = {}
        self.locators: dict[int, str] = {}  # where site k's router listens
        self.locator = ""  # site 1's
        self.sockets: Path | None = None  # the routers' Unix sockets (a short path: sun_path holds 108 bytes)
        self.proxies: dict[int, FaultProxy] = {}
        self.segments = [self.mcap]
        self.watcher: Watcher | None = None
        self.injector: FaultInjector | None = None
        # set by a caller's SIGINT handler: every wait below ends with KeyboardInterrupt at its next look,
        # so a Ctrl-C is never lost (Python's own raises anywhere, even where an exception is only printed)
        self.interrupted = threading.Event()
        self.over = False  # the watcher heard every trial's results

    def _interruptible(self) -> None:
        if self.interrupted.is_set():
            raise KeyboardInterrupt

    @property
    def live(self) -> LiveView | None:
        return self.watcher.live if self.watcher is not None else None

    def site(self, hub: int) -> int:
        """Hubs in blocks of consecutive numbers, one block per site."""
        return 1 + self.hubs.index(hub) * self.sites // len(self.hubs)

    def spawn(self, role: str, args: list[str], name: str | None = None) -> Process:
        """Start ``mrta ARGS`` where ``role`` runs, as process ``name`` (default: the role), its
        diagnostics (stderr) to ``<name>.log``; what it prints on stdout is for whoever runs a role by
        hand, and on the bus here. A router, or a role elsewhere, is the command ``python -m comms.cli
        ARGS``; any other role is forked from the role server."""
        name = name or role
        self.commands.setdefault(name, args)
        log = self.folder / f"{name}.log"
        popen: subprocess.Popen | Forked
        if role in self.hosts.prefix or role in self.routers:
            with open(log, "ab") as out:  # the child holds its own copy of the descriptor
                popen = subprocess.Popen(
                    [*self.hosts.prefix.get(role, []), sys.executable, "-m", "comms.cli", *args],
                    stdout=subprocess.DEVNULL, stderr=out, stdin=subprocess.DEVNULL, start_new_session=True,
                    env={**os.environ, "PYTHONUNBUFFERED": "1"},
                )
        else:
            popen = Forked(args, log)
        proc = self.processes[name] = Process(name, popen, log)
        return proc

    def _connection(self, role: str, via: str | None = None) -> list[str]:
        args = ["--connect", via or self.locator, "--credentials", str(self.credentials[role]), "--run", self.run]
        if self.tls:
            files = self.tls_files[role]
            args += ["--tls-ca", str(files.ca), "--tls-cert", str(files.cert), "--tls-key", str(files.key)]
        return args

    def _socket(self, router: str) -> str:
        return f"{UNIX_SOCKET}/{self.sockets}/{router}.sock"

    def _watcher_config(self, router: str) -> dict:
        return acl.client_config([self._socket(router)], acl.read_credentials(self.credentials[acl.WATCHER]))

    def _listening(self, router: Process) -> str:
        """Where a router listens for the roles, from its admin space, asked over its local socket
        as soon as it accepts a session there."""
        conf = acl.dumps(self._watcher_config(router.role))
        deadline = time.monotonic() + self.start_timeout
        while router.popen.poll() is None and time.monotonic() < deadline:
            self._interruptible()
            try:
                with zenoh.open(zenoh.Config.from_json5(conf)) as session:
                    for zid in session.info.routers_zid():
                        return next(x for x in locators(session, zid) if not x.startswith(UNIX_SOCKET))
            except (zenoh.ZError, RuntimeError):  # not listening yet, or its admin space not answering yet
                pass
            time.sleep(0.05)
        raise DeployError(f"{router.role} did not start (see {router.log}): {router.tail()}")

    def _start_routers(self) -> None:
        """Site 1's router, then each other site's, linked to it."""
        for k, name in enumerate(self.routers, start=1):
            address = self.hosts.routers.get(k, "127.0.0.1")
            conf = acl.router_config(
                self.graph, self.keys, self.credentials["users"], planner=self.planner,
                listen=f"{'tls' if self.tls else 'tcp'}/{address}:0", tls=self.tls_files.get(name),
                peers=[r for r in self.routers if r != name], connect=[self.locators[1]] if k > 1 else [],
                login=acl.read_credentials(self.credentials[name]) if k > 1 else None)
            conf["listen"]["endpoints"].append(self._socket(name))
            path = private_write(self.folder / f"{name}.json5", acl.dumps(conf))
            self.locators[k] = self._listening(self.spawn(name, ["router", "--zenoh-config", str(path),
                                                                 "--run", self.run]))
        self.locator = self.locators[1]

    def wait_alive(self, tokens: dict[str, tuple[int, Process]]) -> None:
        """Until each name's liveliness token (under ``P/alive/``) has appeared as often as given; a
        process that ends first, or a token not there within start_timeout, fails the start."""
        assert self.watcher is not None
        deadline = time.monotonic() + self.start_timeout
        while waiting := [p for name, (n, p) in tokens.items() if self.watcher.appeared(name) < n]:
            self._interruptible()
            for p in waiting:
                if p.popen.poll() is not None or time.monotonic() > deadline:
                    raise DeployError(f"{p.role} did not start (see {p.log}): {p.tail()}")
            time.sleep(0.02)

    def start(self) -> None:
        private_dir(self.folder)
        settings = private_write(self.folder / "config.json", self.config.model_dump_json(indent=2))
        serve(["run", "--config", str(settings)])
        self.sockets = Path(tempfile.mkdtemp(prefix="mrta-"))  # mode 0700: the owner's only
        names = acl.roles(self.hubs, planner=self.planner)
        self.credentials = acl.Credentials.generate(names + self.routers[1:]).write(self.folder / "credentials")
        if self.tls:
            addresses = {name: [self.hosts.routers[k]] if k in self.hosts.routers else ["localhost", "127.0.0.1"]
                         for k, name in enumerate(self.routers, start=1)}
            self.tls_files = make_run_pki(self.folder / "credentials", self.run, names, addresses)

        self._start_routers()
        if self.attach is not None:
            self.attach(self)
        router_conf = self.folder / "router.json5"

        # every role at once: the world waits on the bus for the others before it publishes anything
        self.spawn(acl.RECORDER, ["record", *self._connection(acl.RECORDER), "--out", str(self.mcap),
                                  "--router-config", str(router_conf)])
        for h in sorted(self.faults.proxied_hubs()) if self.faults else ():
            host, port = self.locators[self.site(h)].split("/", 1)[1].rsplit(":", 1)
            self.proxies[h] = FaultProxy((host, int(port))).start()
        for h in self.hubs:
            scheme = self.locator.split("/", 1)[0]  # the proxy relays bytes: TLS passes through it
            via = (self.proxies[h].endpoint.replace("tcp/", f"{scheme}/", 1)
                   if h in self.proxies else self.locators[self.site(h)])
            self.spawn(acl.hub_role(h), ["hub", "--hub", str(h), *self._connection(acl.hub_role(h), via),
                                         "--sim-config", str(settings)])
        if self.planner:
            self.spawn(acl.PLANNER, ["planner", *self._connection(acl.PLANNER), "--sim-config", str(settings)])
        if self.faults:
            self.injector = FaultInjector(self, self.faults)  # its spares start with the roles
        wait_for = [acl.RECORDER, acl.WATCHER] + ([acl.PLANNER] if self.planner else [])
        world_args = ["world", *self._connection(acl.WORLD), "--sim-config", str(settings),
                      "--wait-for", ",".join(wait_for), "--round-timeout", str(self.round_timeout),
                      "--start-timeout", str(self.start_timeout)]
        if self.realtime:
            world_args += ["--realtime", str(self.realtime)]
        if not self.viz:
            world_args.append("--no-viz")
        self.spawn(acl.WORLD, world_args)
        # the watcher's session while the roles start (it hears the tokens declared before it too)
        self.watcher = Watcher(self._watcher_config(self.routers[0]), self.keys)
        if self.live_port is not None:
            self.watcher.serve_map(self.live_port)
        self.wait_alive({role: (1, self.processes[role]) for role in acl.roles(self.hubs, planner=self.planner)
                         if role != acl.WATCHER})

    def results(self, on_progress=None) -> list[wire.ResultsMsg]:
        """The world's results, one per trial, as the watcher heard them, as soon as it heard the last
        one (a world that exits first fails the run, after a grace for results still on their way).
        Each tick's commit is progress (``on_progress(trial, t)``) and moves the fault plan on."""
        assert self.watcher is not None
        world = self.processes[acl.WORLD]
        results: dict[int, wire.ResultsMsg] = {}
        done = -1  # the last tick committed, counted over the trials
        code: int | None = None
        until = 0.0
        while True:
            self._interruptible()
            try:
                msg = self.watcher.heard.get(timeout=0.1)
            except queue.Empty:
                if code is None and (code := world.popen.poll()) is not None:
                    until = time.monotonic() + (RESULTS_GRACE if code == 0 else 0.0)
                if code is not None and time.monotonic() > until:
                    break
                continue
            if isinstance(msg, wire.ResultsMsg):
                results.setdefault(msg.trial, msg)
                if len(results) == self.config.trials:
                    self.over = True
                    break  # the run's record is complete: stop() ends the world with the other roles
            elif isinstance(msg, wire.CommitMsg) and msg.trial * self.config.horizon + msg.t > done:
                done = msg.trial * self.config.horizon + msg.t
                if self.injector is not None:
                    self.injector.after_tick(done)
                if on_progress is not None:
                    on_progress(msg.trial, msg.t)
        if len(results) != self.config.trials:
            raise DeployError(f"the world exited with status {code} after {len(results)} of {self.config.trials} "
                              f"trial(s) (see {world.log}): {world.tail()}")
        return [results[trial] for trial in sorted(results)]

    def stop(self) -> None:
        """Stop every process: hubs, planner and world first, then the recorder, then the routers; once
        the run is over (every trial's results heard), the recorder first: nobody has anything more to
        say, and what it has still to hear comes from processes that are still up (stopped after them,
        it lacked the last maps and results of 2 runs in 24 under load: what it had still to hear did
        not come once their sessions were closed). A recorder still starting is let come up first,
        so that a run stopped at any time leaves a finished recording."""
        recorder = self.processes.get(acl.RECORDER)
        if self.watcher is not None and recorder is not None:
            deadline = time.monotonic() + self.start_timeout
            while (not self.watcher.appeared(acl.RECORDER) and recorder.popen.poll() is None
                   and time.monotonic() < deadline):
                time.sleep(0.02)
        if self.watcher is not None:
            self.watcher.close()
            self.watcher = None
        for proxy in self.proxies.values():
            proxy.stop()
        for p in self.processes.values():
            if p.popen.poll() is None:
                p.popen.send_signal(signal.SIGCONT)  # a stalled process cannot handle SIGTERM
        routers = self.routers[::-1]
        others = [r for r in self.processes if r != acl.RECORDER and r not in routers]
        for group in ([acl.RECORDER], others, routers) if self.over else (others, [acl.RECORDER], routers):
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
        if self.sockets is not None:
            shutil.rmtree(self.sockets, ignore_errors=True)

    def role_args(self, name: str) -> list[str]:
        """Process ``name``'s arguments as first started."""
        return list(self.commands[name])

    def signal_role(self, name: str, signum: int) -> None:
        self.processes[name].popen.send_signal(signum)

    def link(self, hub: int) -> FaultProxy:
        return self.proxies[hub]

    def release_spare(self, spare: str, token: str, role: str) -> None:
        """The waiting process ``spare`` takes ``role``: its token ``token`` up, released, ready (the
        role's token once more)."""
        assert self.watcher is not None
        process = self.processes[spare]
        self.wait_alive({token: (1, process)})
        before = self.watcher.appeared(role)
        process.popen.send_signal(signal.SIGUSR1)
        self.processes[role] = self.processes.pop(spare)  # in the processes at every moment
        self.wait_alive({role: (before + 1, process)})

    def add_segment(self, path: Path) -> None:
        self.segments.append(path)

    def restart_router(self) -> None:
        """Kill site 1's router and start it again where it listened (clients reconnect by
        themselves); back when the watcher is attached to the new one."""
        assert self.watcher is not None
        name = self.routers[0]
        before = self.watcher.router()
        self.processes[name].popen.kill()
        self.processes[name].popen.wait()
        router = self.spawn(name, [*self.commands[name], "--listen", self.locator, "--listen", self._socket(name)])
        deadline = time.monotonic() + self.start_timeout
        while (now := self.watcher.router()) is None or now == before:
            self._interruptible()
            if router.popen.poll() is not None or time.monotonic() > deadline:
                raise DeployError(f"{name} did not start again (see {router.log}): {router.tail()}")
            time.sleep(0.05)

    def __enter__(self) -> Deployment:
        try:
            self.start()
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
