"""A process's Zenoh session: publish validated models, receive and validate, count what is rejected.

Every role process (world, hub, planner, recorder, watcher) is a :class:`Node`: a client session
attached to the run's router with the role's credentials, scouting off, a liveliness token under
``P/alive/<role>``, and a clean close (an open session with a callback subscriber would hang the
process at exit).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import zenoh

from comms.bus import tls
from comms.bus.acl import client_config, read_credentials, spare_token
from comms.bus.private import shared_by_others
from comms.bus.wire import Keys, Rejected, Wire, decode, schema_name
from world.config import ConfigError

LOG_REJECTIONS = 20  # rejections logged in full per process; the rest only counted
LINGER = 0.3  # seconds a session stays open after its last put


def add_connection_flags(p: argparse.ArgumentParser) -> None:
    """zenoh-python's usual connection flags, shared by every role."""
    g = p.add_argument_group("connection")
    g.add_argument("-e", "--connect", action="append", default=[], metavar="ENDPOINT",
                   help="router endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)")
    g.add_argument("-l", "--listen", action="append", default=[], metavar="ENDPOINT",
                   help="endpoint to listen on (router: default tcp/127.0.0.1:0, a free port)")
    g.add_argument("--zenoh-config", dest="zenoh_config", metavar="FILE",
                   help="a Zenoh configuration file (JSON5) used as the base; the flags above override it")
    g.add_argument("--credentials", metavar="FILE", help="file holding 'user:password' for this role")
    add_tls_flags(g)
    g.add_argument("--run", required=True, help="run id: the key prefix mrta/<run> this process works under")
    g.add_argument("--wait-release", dest="wait_release", type=int, metavar="N",
                   help="be spare N of this role: load everything, connect, hold the liveliness token "
                   "P/alive/<role>/spare/N, and only on SIGUSR1 take the role (subscribe, hold the role's token); "
                   "started ahead of a planned restart, so that the restart does not wait for Python to start")


def add_tls_flags(g) -> None:
    g.add_argument("--tls-ca", dest="tls_ca", metavar="FILE", help="the run CA's certificate (mrta acl --tls)")
    g.add_argument("--tls-cert", dest="tls_cert", metavar="FILE", help="this role's certificate")
    g.add_argument("--tls-key", dest="tls_key", metavar="FILE", help="this role's private key (mode 0600)")
    g.add_argument("--insecure", action="store_true",
                   help="allow plain TCP to or from an address off this machine (refused otherwise)")


def tls_files(args: argparse.Namespace) -> tls.TlsFiles | None:
    given = [args.tls_ca, args.tls_cert, args.tls_key]
    if not any(given):
        return None
    if not all(given):
        raise ConfigError("--tls-ca, --tls-cert and --tls-key go together")
    return tls.TlsFiles(*map(Path, given))


def _leaves(value: Any, path: str = ""):
    if isinstance(value, dict) and value:
        for key, sub in value.items():
            yield from _leaves(sub, f"{path}/{key}" if path else key)
    else:
        yield path, value


def layered_config(base_file: str | None, overrides: dict[str, Any]) -> zenoh.Config:
    """A Zenoh configuration file (if any) with ``overrides`` merged in: each leaf value (a scalar or a
    list, e.g. ``connect/endpoints``) replaces the file's, every other setting of the file stays."""
    try:
        conf = zenoh.Config.from_file(base_file) if base_file else zenoh.Config()
        for path, value in _leaves(overrides):
            conf.insert_json5(path, json.dumps(value))
    except zenoh.ZError as e:
        raise ConfigError(f"{base_file or 'zenoh configuration'}: {one_line(e)}") from None
    return conf


def one_line(e: Exception) -> str:
    """Zenoh's error text on one line, bounded."""
    text = " ".join(str(e).split())
    return text if len(text) <= 300 else text[:297] + "..."


def open_session(conf: zenoh.Config) -> zenoh.Session:
    """``zenoh.open``, its refusal (an unreachable or malformed endpoint, a wrong login) one line."""
    try:
        return zenoh.open(conf)
    except zenoh.ZError as e:
        raise ConfigError(f"cannot open a Zenoh session: {one_line(e)}") from None


def checked(conf: zenoh.Config, *, role: str | None, insecure: bool) -> zenoh.Config:
    """Refuse (ConfigError, before any connection) unusable TLS files and clear text off this machine."""
    try:
        tls.check_config(conf, role)
    except tls.TlsError as e:
        raise ConfigError(str(e)) from None
    clear = None if insecure else tls.plaintext_off_loopback(conf)
    if clear:
        raise ConfigError(f"{clear} is off this machine and not TLS: use tls/ with --tls-ca/--tls-cert/--tls-key "
                          "(mrta acl --tls makes them), or pass --insecure")
    return conf


def role_credentials(path: str | None) -> tuple[str, str] | None:
    if path is None:
        return None
    try:
        creds = read_credentials(path)
        mode = shared_by_others(Path(path))
    except (OSError, ValueError) as e:
        raise ConfigError(str(e) if isinstance(e, ValueError) else f"{path}: {e.strerror}") from None
    if mode is not None:
        raise ConfigError(f"{path}: password file is accessible to group or others (mode {mode:04o}); chmod 600 it")
    return creds


def session_config(args: argparse.Namespace) -> zenoh.Config:
    try:
        Keys(args.run)
    except ValueError as e:
        raise ConfigError(str(e)) from None
    creds = role_credentials(args.credentials)
    overrides = client_config(args.connect, creds, tls_files(args))
    if not args.connect and args.zenoh_config:
        overrides.pop("connect")
    if args.listen:
        overrides["listen"] = {"endpoints": args.listen}
    conf = layered_config(args.zenoh_config, overrides)
    return checked(conf, role=creds[0] if creds else None, insecure=args.insecure)


class Node:
    """``spare``: this process is that spare of the role (see ``--wait-release``): the constructor
    returns once it is released, and ends the process if ``stop`` is set first."""

    def __init__(self, conf: dict | zenoh.Config, keys: Keys, role: str, *, spare: int | None = None,
                 stop: threading.Event | None = None) -> None:
        self.keys = keys
        self.role = role
        if isinstance(conf, dict):
            conf = zenoh.Config.from_json5(json.dumps(conf))
        self.session = open_session(conf)
        self._subscribers: list[zenoh.Subscriber] = []
        self._token: zenoh.LivelinessToken | None = None
        self.rejected: Counter[str] = Counter()
        self._lock = threading.Lock()
        if spare is not None:
            self._wait_release(spare, stop or threading.Event())

    def _wait_release(self, spare: int, stop: threading.Event) -> None:
        released = threading.Event()
        # the handler before the token: whoever sees the token may signal at once
        signal.signal(signal.SIGUSR1, lambda signum, frame: released.set())
        token = self.session.liveliness().declare_token(self.keys.alive(spare_token(self.role, spare)))
        while not released.wait(0.1):
            if stop.is_set():
                token.undeclare()
                self.session.close()
                raise SystemExit(0)
        token.undeclare()

    def publish(self, key: str, msg: Wire) -> None:
        self.session.put(key, msg.model_dump_json(),
                         encoding=zenoh.Encoding.APPLICATION_JSON.with_schema(schema_name(msg)),
                         congestion_control=zenoh.CongestionControl.BLOCK)

    def subscribe(self, key: str, handler: Callable[[str, Wire], None]) -> None:
        """Validated messages on ``key`` to ``handler(key, msg)`` (on the subscriber's thread): each of
        the kind its key carries, and a hub's only on that hub's keys (:meth:`Keys.misplaced`)."""

        def receive(sample: zenoh.Sample) -> None:
            where = str(sample.key_expr)
            try:
                msg = decode(where, str(sample.encoding), sample.payload.to_bytes())
            except Rejected as e:
                self.reject(where, e.reason)
                return
            why = self.keys.misplaced(where, msg)
            if why is not None:
                self.reject(where, why)
                return
            try:
                handler(where, msg)
            except Exception as e:  # a message that breaks the handler must not stop the process
                self.reject(where, f"handling failed: {type(e).__name__}: {e}")

        self._subscribers.append(
            self.session.declare_subscriber(key, receive, allowed_origin=zenoh.Locality.REMOTE))

    def announce(self) -> None:
        """Declare this role alive: call after subscribing, so that whoever waits for it can talk to it."""
        self._token = self.session.liveliness().declare_token(self.keys.alive(self.role))

    def reject(self, key: str, reason: str) -> None:
        with self._lock:
            self.rejected[reason.split(":")[0]] += 1
            n = sum(self.rejected.values())
        if n <= LOG_REJECTIONS:
            print(f"{self.role}: rejected message on {key}: {reason}", file=sys.stderr, flush=True)

    def alive_roles(self, timeout: float = 1.0) -> set[str]:
        return {str(r.ok.key_expr).rsplit("/", 1)[-1]
                for r in self.session.liveliness().get(self.keys.alive_all, timeout=timeout) if r.ok}

    def close(self) -> None:
        # Closing a session drops what still sits in its transmission queue (seen with a burst of
        # large messages just before close): give the last puts time to leave.
        time.sleep(LINGER)
        if self.rejected:
            print(f"{self.role}: rejected {sum(self.rejected.values())} message(s): {dict(self.rejected)}",
                  file=sys.stderr, flush=True)
        for sub in self._subscribers:
            sub.undeclare()
        self._subscribers.clear()
        if self._token is not None:
            self._token.undeclare()
        self.session.close()


def stop_on_signals() -> threading.Event:
    """An event set by SIGINT or SIGTERM, so that the main thread can close the session and exit."""
    stop = threading.Event()

    def handler(signum, frame):
        stop.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    return stop
