"""Roles on separate hosts: Linux network namespaces, one per role, joined by veth links to a bridge in
a namespace of its own, addresses 10.213.0.0/24 on those links only. Everything here is created by
the test and removed by its fixture's finalizer, also on failure; nothing touches the machine's own
namespace. Skipped (with the reason) where ``ip netns`` is refused.

Topology (each box a namespace, each line a veth pair, all joined by the bridge br0 in ``<id>-br``):

    router 10.213.0.1   router2 10.213.0.2   world .3   recorder .4   hub h .(10+h)   spy k .(20+k)
"""

import json
import os
import secrets
import shutil
import signal
import subprocess
import sys
import time
import pytest

from comms.bus.acl import hub_role, router_name
from comms.recording.audit import audit
from comms.bus.tls import make_run_pki
from comms.deploy.deployment import Deployment, Hosts
from comms.local import run_episode
from comms.recording.read import read
from agents.registry import load_config as load

pytestmark = [pytest.mark.netns, pytest.mark.timeout(90)]
SUBNET = "10.213.0"
HOSTS = {"router": 1, "router2": 2, "world": 3, "recorder": 4,
         **{hub_role(h): 10 + h for h in range(1, 6)}, "spy1": 21, "spy2": 22}

SPY = """
import json, signal, sys, threading, zenoh
conf, seconds = json.loads(sys.argv[1]), float(sys.argv[2])
stop = threading.Event()
signal.signal(signal.SIGINT, lambda *_: stop.set())
try:
    session = zenoh.open(zenoh.Config.from_json5(json.dumps(conf)))
except zenoh.ZError as e:
    print("refused", e, flush=True)
    sys.exit(3)
heard = set()
subscriber = session.declare_subscriber("**", lambda s: heard.add(str(s.key_expr)))
print("ready", flush=True)
stop.wait(seconds)
print(json.dumps(sorted(heard)), flush=True)
subscriber.undeclare()  # closing a session that still has a callback subscriber can hang (as Node.close)
session.close()
"""


def _ip(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10)


class Network:
    """Namespaces and links of one test; ``remove`` deletes every one (a namespace takes its veth ends along)."""

    def __init__(self) -> None:
        self.id = "mrta" + secrets.token_hex(3)
        self.bridge = f"{self.id}-br"
        self.namespaces: list[str] = []
        self.created_at = time.monotonic()

    def ns(self, host: str) -> str:
        return f"{self.id}-{host}"

    def _add_ns(self, name: str) -> None:
        out = _ip("netns", "add", name)
        if out.returncode != 0:
            raise RuntimeError(f"ip netns add {name}: {out.stderr.strip()}")
        self.namespaces.append(name)
        self._run(name, "link", "set", "lo", "up")

    def _run(self, ns: str | None, *args: str) -> None:
        out = _ip(*(["-n", ns] if ns else []), *args)
        if out.returncode != 0:
            raise RuntimeError(f"ip {' '.join(args)}: {out.stderr.strip()}")

    def build(self) -> None:
        self._add_ns(self.bridge)
        self._run(self.bridge, "link", "add", "br0", "type", "bridge")
        self._run(self.bridge, "link", "set", "br0", "up")
        for host, n in HOSTS.items():
            ns = self.ns(host)
            self._add_ns(ns)
            # both ends made inside the namespaces: no link ever exists in the machine's own namespace
            self._run(ns, "link", "add", "eth0", "type", "veth", "peer", "name", f"p{n}", "netns", self.bridge)
            self._run(ns, "addr", "add", f"{SUBNET}.{n}/24", "dev", "eth0")
            self._run(ns, "link", "set", "eth0", "up")
            self._run(self.bridge, "link", "set", f"p{n}", "master", "br0")
            self._run(self.bridge, "link", "set", f"p{n}", "up")

    def remove(self) -> list[str]:
        left = []
        for name in reversed(self.namespaces):
            if _ip("netns", "del", name).returncode != 0:
                left.append(name)
        self.namespaces.clear()
        return left

    def prefix(self, host: str) -> list[str]:
        return ["ip", "netns", "exec", self.ns(host)]


@pytest.fixture
def network():
    if shutil.which("ip") is None:
        pytest.skip("iproute2 is not installed (no 'ip' command)")
    net = Network()
    probe = _ip("netns", "add", net.bridge)
    if probe.returncode != 0:
        pytest.skip(f"ip netns is refused here: {probe.stderr.strip()}")
    _ip("netns", "del", net.bridge)
    try:
        net.build()
        print(f"\nnetwork {net.id}: {len(net.namespaces)} namespaces built in "
              f"{time.monotonic() - net.created_at:.2f} s")
        yield net
    finally:
        left = net.remove()
        assert left == [], f"namespaces not removed: {left}"
        assert not [n for n in _ip("netns", "list").stdout.split() if n.startswith(net.id)]


class Spies:
    """Spy processes (test-side Zenoh clients) in their own hosts; stopped by pid at the end."""

    def __init__(self, net: Network) -> None:
        self.net = net
        self.procs: dict[str, subprocess.Popen] = {}

    def start(self, host: str, conf: dict, seconds: float) -> subprocess.Popen:
        p = subprocess.Popen([*self.net.prefix(host), sys.executable, "-c", SPY, json.dumps(conf), str(seconds)],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=os.environ.copy())
        self.procs[host] = p
        return p

    def wait_ready(self, host: str) -> None:
        line = self.procs[host].stdout.readline()
        assert line.startswith("ready"), f"{host}: {line} {self.procs[host].stderr.read()[-500:]}"

    def heard(self, host: str) -> set[str]:
        self.procs[host].send_signal(signal.SIGINT)
        out, err = self.procs[host].communicate(timeout=20)
        assert self.procs[host].returncode == 0, err[-500:]
        return set(json.loads(out.strip().splitlines()[-1]))

    def stop(self) -> None:
        for p in self.procs.values():
            if p.poll() is None:
                p.kill()
                p.wait()


def _client(locator: str, d: Deployment, role: str, files=None) -> dict:
    from comms.bus.acl import client_config, read_credentials

    return client_config([locator], read_credentials(d.credentials[role]), files or d.tls_files[role])


def _placement(net: Network, sites: int) -> Hosts:
    roles = ["world", "recorder", *(hub_role(h) for h in range(1, 6))] + [router_name(k) for k in range(1, sites + 1)]
    return Hosts(prefix={r: net.prefix(r) for r in roles},
                 routers={k: f"{SUBNET}.{HOSTS[router_name(k)]}" for k in range(1, sites + 1)})


def _equals_simulate(config, results) -> None:
    for trial, result in enumerate(results):
        expected = run_episode(config, trial)
        assert result.outcomes == expected.outcomes
        assert (result.dispatches, result.wasted_trips, result.rejected) == (expected.dispatches,
                                                                            expected.wasted_trips, 0)


def test_a_trial_over_tls_on_separate_hosts_equals_simulate(network, tmp_path):
    config = load(graph="ring", horizon=40, arrivals_until=25, trials=1)
    started = time.monotonic()
    with Deployment(config, logs=tmp_path, tls=True, hosts=_placement(network, 1)) as d:
        assert d.locator.startswith(f"tls/{SUBNET}.1:")
        ticks: list[float] = []
        results = [m.core() for m in d.results(lambda trial, t: ticks.append(time.monotonic()))]
        up, ran = ticks[0] - started, ticks[-1] - ticks[0]
        spies = Spies(network)
        try:
            # a hub host with hub 1's password and another run's CA, certificate and key: refused by
            # the router; with this run's: let in (the control)
            other = make_run_pki(tmp_path / "other", "other", [hub_role(1)], {"router": [f"{SUBNET}.1"]})
            spies.start(hub_role(1), _client(d.locator, d, hub_role(1), other[hub_role(1)]), 10)
            spies.start("spy1", _client(d.locator, d, hub_role(1)), 10)
            refused = spies.procs[hub_role(1)]
            out, _ = refused.communicate(timeout=30)
            assert refused.returncode == 3 and out.startswith("refused"), out
            spies.wait_ready("spy1")
            spies.heard("spy1")
        finally:
            spies.stop()
    _equals_simulate(config, results)
    print(f"separate hosts, one router: first tick after {up:.1f} s, then {len(ticks) - 1} ticks in {ran:.2f} s "
          f"({(len(ticks) - 1) / ran:.0f} ticks/s)")


def test_two_sites_each_router_enforces_the_acl(network, tmp_path):
    """Hubs 1-3 at site 1 (with the world and recorder), hubs 4-5 at site 2; a spy logged in as hub 1
    at either site hears exactly hub 1's share, and the outcomes equal mrta simulate."""
    config = load(policy="hungarian", graph="ring", horizon=40, arrivals_until=25, trials=1)
    spies = Spies(network)
    seconds = 60.0  # at most: they are stopped when the trial is over

    def attach(d: Deployment) -> None:
        for k, host in ((1, "spy1"), (2, "spy2")):
            spies.start(host, _client(d.locators[k], d, hub_role(1)), seconds)
        for host in ("spy1", "spy2"):
            spies.wait_ready(host)

    started = time.monotonic()
    try:
        with Deployment(config, logs=tmp_path, tls=True, sites=2, hosts=_placement(network, 2),
                        attach=attach, realtime=0.02) as d:
            assert [d.site(h) for h in d.hubs] == [1, 1, 1, 2, 2]
            assert d.locators[2].startswith(f"tls/{SUBNET}.2:")
            results = [m.core() for m in d.results()]
            ran = time.monotonic() - started
            heard = {host: spies.heard(host) for host in ("spy1", "spy2")}
    finally:
        spies.stop()
    _equals_simulate(config, results)
    assert audit(read(d.mcap)).ok  # the recorded ACL is the graph's, with the link to site 2's router
    # ring over 5 hubs: hub 1 observes 2 (site 1) and 5 (site 2); Hungarian sends no round messages
    allowed = {d.keys.start, d.keys.tick(1)} | {
        f(g) for g in (2, 5) for f in (d.keys.status, d.keys.proposal)}
    for host, keys in heard.items():
        assert keys == allowed, host
    print(f"two sites: {config.horizon} ticks paced at 0.02 s in {ran:.1f} s with start-up")
