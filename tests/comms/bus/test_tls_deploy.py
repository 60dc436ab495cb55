"""mrta run over mutual TLS on loopback: the same outcomes as in-process, nothing readable on the link,
and only the run's own certificate together with the role's own password gets anything."""

import json
import socket
import threading
import time

import pytest
import zenoh

from comms.bus.acl import client_config, hub_role, read_credentials
from comms.recording.audit import audit
from comms.bus.tls import TlsFiles, make_run_pki
from comms.deploy.deployment import Deployment
from comms.local import run_episode
from comms.recording.read import read
from agents.registry import load_config as load

pytestmark = pytest.mark.timeout(120)


class Relay:
    """A TCP relay on loopback that keeps every byte it passes (what a capture on the link shows)."""

    def __init__(self, target: tuple[str, int]) -> None:
        self.target = target
        self.seen = bytearray()
        self._server = socket.create_server(("127.0.0.1", 0))
        self.port = self._server.getsockname()[1]
        self._sockets = [self._server]
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while True:
            try:
                client, _ = self._server.accept()
            except OSError:
                return
            try:
                upstream = socket.create_connection(self.target)
            except OSError:  # the router has gone (the end of the run)
                client.close()
                continue
            self._sockets += [client, upstream]
            for a, b in ((client, upstream), (upstream, client)):
                threading.Thread(target=self._pump, args=(a, b), daemon=True).start()

    def _pump(self, src: socket.socket, dst: socket.socket) -> None:
        try:
            while data := src.recv(65536):
                self.seen += data
                dst.sendall(data)
        except OSError:
            pass

    def close(self) -> None:
        for s in self._sockets:
            s.close()


def _open(conf: dict) -> zenoh.Session:
    return zenoh.open(zenoh.Config.from_json5(json.dumps(conf)))


@pytest.mark.parametrize("secure", [True, False], ids=["tls", "tcp"])
def test_a_run_over_tls_equals_simulate_and_its_link_shows_nothing(tmp_path, secure):
    config = load(policy="hungarian", graph="ring", horizon=50, arrivals_until=30, trials=1)  # statuses too
    heard, spies, relays = [], [], []

    def attach(d: Deployment) -> None:
        """A spy logged in as hub 1 through a relay, subscribed before any role starts."""
        scheme, address = d.locator.split("/", 1)
        relay = Relay((address.rsplit(":", 1)[0], int(address.rsplit(":", 1)[1])))
        relays.append(relay)
        spy = _open(client_config([f"{scheme}/127.0.0.1:{relay.port}"], read_credentials(d.credentials[hub_role(1)]),
                                  d.tls_files.get(hub_role(1))))
        spies.append(spy)
        spy.declare_subscriber("**", lambda s: heard.append(str(s.key_expr)), allowed_origin=zenoh.Locality.REMOTE)

    try:
        with Deployment(config, logs=tmp_path, tls=secure, realtime=0.01, attach=attach) as d:
            assert d.locator.startswith("tls/" if secure else "tcp/")
            results = [m.core() for m in d.results()]
            time.sleep(0.3)
    finally:
        for s in spies:
            s.close()
        for r in relays:
            r.close()
    assert results[0].outcomes == run_episode(config, 0).outcomes
    assert audit(read(d.mcap)).ok  # the recorded ACL (with certificate names) is the graph's
    # ring: hub 1 observes 2 and 5; Hungarian decides in one round, so the world sends no round message
    allowed = {d.keys.start, d.keys.tick(1)} | {
        f(g) for g in (2, 5) for f in (d.keys.status, d.keys.proposal)}
    assert set(heard) == allowed  # the spy heard its share, through the relay
    captured = bytes(relays[0].seen)
    assert len(captured) > 10_000
    plain = [d.run.encode(), b"hub/2/status", b"world/tick/1", b'"outcome"', b"hub1"]
    if secure:
        assert [p for p in plain if p in captured] == []
    else:
        assert all(p in captured for p in plain)


def test_only_this_runs_certificate_with_the_roles_own_password_gets_anything(tmp_path):
    config = load(horizon=20, arrivals_until=10, trials=1)
    other = make_run_pki(tmp_path / "other", "other", ["hub1"], {"router": ["127.0.0.1"]})["hub1"]
    with Deployment(config, logs=tmp_path, tls=True, realtime=0.1) as d:
        mine = d.tls_files[hub_role(1)]
        creds = read_credentials(d.credentials[hub_role(1)])
        no_cert = client_config([d.locator], creds)
        no_cert["transport"]["link"] = {"tls": {"root_ca_certificate": str(mine.ca)}}
        refused = {
            "no client certificate": no_cert,
            "another run's CA and certificate": client_config([d.locator], creds, other),
            "another run's certificate": client_config([d.locator], creds, TlsFiles(mine.ca, other.cert, other.key)),
            "a wrong password": client_config([d.locator], (creds[0], "wrong"), mine),
            "plain tcp to the tls port": client_config(["tcp/" + d.locator.split("/", 1)[1]], creds),
        }
        for why, conf in refused.items():
            with pytest.raises(zenoh.ZError):
                _open(conf).close()
                pytest.fail(f"opened with {why}")
        # hub 2's certificate with hub 1's password: both valid, but no subject has that pair (the
        # same listener with hub 1's own pair, as a control, hears its share)
        heard = {"stolen": [], "own": []}
        sessions = {"stolen": _open(client_config([d.locator], creds, d.tls_files[hub_role(2)])),
                    "own": _open(client_config([d.locator], creds, mine))}
        try:
            for name, s in sessions.items():
                s.declare_subscriber("**", lambda sample, name=name: heard[name].append(str(sample.key_expr)),
                                     allowed_origin=zenoh.Locality.REMOTE)
            d.results()
        finally:
            for s in sessions.values():
                s.close()
    assert heard["stolen"] == [] and d.keys.tick(1) in heard["own"]
