"""A role's Zenoh session configuration from its command line: zenoh-python's connection flags, a
configuration file with the flags merged in, the checks before any connection (TLS files, clear text
off this machine, credentials' modes), and the signals that stop a role.

Light on purpose (no model, no wire): the router's process needs nothing more.
"""

from __future__ import annotations

import argparse
import json
import signal
import threading
from pathlib import Path
from typing import Any

import zenoh

from comms.bus import tls
from comms.bus.acl import client_config, read_credentials
from comms.bus.private import shared_by_others


def refused(text: str) -> ValueError:
    """The usage error (:class:`world.config.ConfigError`) for ``text``, its module imported only then."""
    from world.config import ConfigError

    return ConfigError(text)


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
        raise refused("--tls-ca, --tls-cert and --tls-key go together")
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
        raise refused(f"{base_file or 'zenoh configuration'}: {one_line(e)}") from None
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
        raise refused(f"cannot open a Zenoh session: {one_line(e)}") from None


def checked(conf: zenoh.Config, *, role: str | None, insecure: bool) -> zenoh.Config:
    """Refuse (ConfigError, before any connection) unusable TLS files and clear text off this machine."""
    try:
        tls.check_config(conf, role)
    except tls.TlsError as e:
        raise refused(str(e)) from None
    clear = None if insecure else tls.plaintext_off_loopback(conf)
    if clear:
        raise refused(f"{clear} is off this machine and not TLS: use tls/ with --tls-ca/--tls-cert/--tls-key "
                          "(mrta acl --tls makes them), or pass --insecure")
    return conf


def role_credentials(path: str | None) -> tuple[str, str] | None:
    if path is None:
        return None
    try:
        creds = read_credentials(path)
        mode = shared_by_others(Path(path))
    except (OSError, ValueError) as e:
        raise refused(str(e) if isinstance(e, ValueError) else f"{path}: {e.strerror}") from None
    if mode is not None:
        raise refused(f"{path}: password file is accessible to group or others (mode {mode:04o}); chmod 600 it")
    return creds


def session_config(args: argparse.Namespace) -> zenoh.Config:
    from comms.bus.wire import Keys

    try:
        Keys(args.run)
    except ValueError as e:
        raise refused(str(e)) from None
    creds = role_credentials(args.credentials)
    overrides = client_config(args.connect, creds, tls_files(args))
    if not args.connect and args.zenoh_config:
        overrides.pop("connect")
    if args.listen:
        overrides["listen"] = {"endpoints": args.listen}
    conf = layered_config(args.zenoh_config, overrides)
    return checked(conf, role=creds[0] if creds else None, insecure=args.insecure)


def stop_on_signals() -> threading.Event:
    """An event set by SIGINT or SIGTERM, so that the main thread can close the session and exit."""
    stop = threading.Event()

    def handler(signum, frame):
        stop.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    return stop
