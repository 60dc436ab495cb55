"""Each role of ``mrta run`` alone (router, world, hub, planner, recorder), and ``mrta acl`` for a
router's configuration: so that roles can run on different machines. A role is such a command
wherever it runs: ``mrta <role> ARGS`` (these are commands of :mod:`comms.cli`), ``python -m
comms.cli <role> ARGS`` on another host, or :func:`main` in a process forked from the role server
(:mod:`comms.deploy.spawn`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from comms.flags import add_episode_flags, commands_parser, config_from, run_command


def cmd_router(args: argparse.Namespace) -> int:
    from comms.bus import router
    from comms.bus.acl import SCOUTING_OFF
    from comms.bus.session import (
        checked,
        layered_config,
        refused,
        stop_on_signals,
        tls_files,
    )
    from comms.bus.tls import router_tls

    overrides: dict = {"mode": "router", "scouting": SCOUTING_OFF, "adminspace": {"enabled": True}}
    files = tls_files(args)
    if args.listen or not args.zenoh_config:
        overrides["listen"] = {"endpoints": args.listen or [f"{'tls' if files else 'tcp'}/127.0.0.1:0"]}
    if files:
        overrides["transport"] = {"link": {"tls": router_tls(files)}}
    if args.users:
        if not Path(args.users).is_file():
            raise refused(f"{args.users}: user table does not exist")
        overrides.setdefault("transport", {})["auth"] = {"usrpwd": {"dictionary_file": args.users}}
    if args.zenoh_config and not Path(args.zenoh_config).is_file():
        raise refused(f"{args.zenoh_config}: router configuration does not exist")
    conf = checked(layered_config(args.zenoh_config, overrides), role=None, insecure=args.insecure)
    return router.main(conf, stop_on_signals())


def cmd_world(args: argparse.Namespace) -> int:
    from comms.bus import world_node
    from comms.bus.session import session_config, stop_on_signals

    config = config_from(args)
    wait_for = {r for r in args.wait_for.split(",") if r}
    return world_node.main(session_config(args), args.run, config, stop_on_signals(), wait_for=wait_for,
                           start_timeout=args.start_timeout, round_timeout=args.round_timeout,
                           realtime=args.realtime, viz=not args.no_viz, spare=args.wait_release)


def cmd_hub(args: argparse.Namespace) -> int:
    from comms.bus import hub_node
    from comms.bus.session import session_config, stop_on_signals
    from world.config import ConfigError

    config = config_from(args)
    if not 1 <= args.hub <= config.depots:
        raise ConfigError(f"hub {args.hub} does not exist (hubs are 1..{config.depots})")
    return hub_node.main(session_config(args), args.run, config, args.hub, stop_on_signals(), args.wait_release)


def cmd_planner(args: argparse.Namespace) -> int:
    from comms.bus import planner_node
    from comms.bus.session import session_config, stop_on_signals

    return planner_node.main(session_config(args), args.run, config_from(args), stop_on_signals(), args.wait_release)


def cmd_record(args: argparse.Namespace) -> int:
    from comms.bus.session import session_config, stop_on_signals
    from comms.recording import recorder

    segment = ({"index": str(args.segment), "previous": args.previous or "", "gap": args.gap or ""}
               if args.segment else None)
    return recorder.main(session_config(args), args.run, Path(args.out), stop_on_signals(),
                         Path(args.router_config) if args.router_config else None, segment, args.wait_release)


def cmd_acl(args: argparse.Namespace) -> int:
    from agents.registry import spec
    from comms.bus import acl
    from comms.bus.wire import Keys
    from world.config import ConfigError

    config = config_from(args)
    g = config.comm_schedule()
    planner = spec(config.policy).global_view
    names = acl.roles(list(g.hubs), planner=planner)
    if args.tls and not args.credentials_dir:
        raise ConfigError("--tls needs --credentials-dir (where the certificates and keys go)")
    creds = acl.Credentials.generate(names)
    where = Path(args.credentials_dir).absolute() / "users.txt" if args.credentials_dir else Path("users.txt")
    files = None
    if args.credentials_dir:
        creds.write(Path(args.credentials_dir))
    if args.tls:
        from comms.bus.tls import make_run_pki

        pki = make_run_pki(Path(args.credentials_dir).absolute(), args.run, names,
                           {acl.router_name(1): args.router_name or ["localhost", "127.0.0.1"]})
        files = pki[acl.router_name(1)]
    print(acl.dumps(acl.router_config(g, Keys(args.run), where, planner=planner, tls=files)))
    return 0


def _router(sub: argparse._SubParsersAction) -> None:
    ro = sub.add_parser("router", help="a Zenoh router (a role of 'mrta run', alone)",
                        description="A Zenoh router in this Python process; prints the locators it listens on.")
    ro.add_argument("-l", "--listen", action="append", default=[], metavar="ENDPOINT",
                    help="endpoint to listen on (default tcp/127.0.0.1:0: loopback, a free port)")
    ro.add_argument("-c", "--zenoh-config", "--config", dest="zenoh_config", metavar="FILE",
                    help="router configuration (JSON5), e.g. the output of 'mrta acl'")
    ro.add_argument("--run", default="", help="(unused by the router; accepted for symmetry)")
    ro.add_argument("--users", metavar="FILE",
                    help="the user table ('user:password' lines), if not the configuration's")
    from comms.bus.session import add_tls_flags

    add_tls_flags(ro.add_argument_group("TLS (the router's certificate and key; clients' certificates are required)"))
    ro.set_defaults(func=cmd_router)


def _world(sub: argparse._SubParsersAction) -> None:
    from comms.bus.session import add_connection_flags

    w = sub.add_parser("world", help="the world process: clock, physics, package arrivals, claims",
                       description="The world: publishes each hub's packages and its drones' outcomes, waits "
                       "for the hubs' proposals in lockstep, dispatches, resolves claims; prints one JSON "
                       "line of results per trial.")
    add_connection_flags(w)
    add_episode_flags(w, "--sim-config")
    w.add_argument("--wait-for", dest="wait_for", default="", help="other roles to wait for, comma-separated")
    w.add_argument("--start-timeout", type=float, default=60.0, dest="start_timeout")
    w.add_argument("--round-timeout", type=float, default=10.0, dest="round_timeout")
    w.add_argument("--realtime", type=float, metavar="SECONDS")
    w.add_argument("--no-viz", action="store_true", dest="no_viz",
                   help="do not publish the map topics (GeoJSON of hubs, drones and packages per tick)")
    w.set_defaults(func=cmd_world)


def _hub(sub: argparse._SubParsersAction) -> None:
    from comms.bus.session import add_connection_flags

    h = sub.add_parser("hub", help="one hub process: plans for its own drones from what it hears",
                       description="One hub: keeps its information set from what the router lets it hear and "
                       "plans for its idle drones with the configured policy.")
    h.add_argument("--hub", type=int, required=True, help="hub number, 1..H")
    add_connection_flags(h)
    add_episode_flags(h, "--sim-config")
    h.set_defaults(func=cmd_hub)


def _planner(sub: argparse._SubParsersAction) -> None:
    from comms.bus.session import add_connection_flags

    pl = sub.add_parser("planner", help="the fleet planner of a global-view policy (scoba)",
                        description="The one centralised role: hears every hub's sensed packages and idle "
                        "drones and answers each hub with its drones' dispatches (complete graph only).")
    add_connection_flags(pl)
    add_episode_flags(pl, "--sim-config")
    pl.set_defaults(func=cmd_planner)


def _record(sub: argparse._SubParsersAction) -> None:
    from comms.bus.session import add_connection_flags

    rec = sub.add_parser("record", help="record every message of a run to MCAP",
                         description="Subscribe to mrta/<run>/** and write every message to one MCAP file.")
    add_connection_flags(rec)
    rec.add_argument("--out", required=True, help="the MCAP file to write")
    rec.add_argument("--router-config", dest="router_config",
                     help="the router's configuration, kept in the recording (for 'mrta audit' to check the ACL)")
    rec.add_argument("--segment", type=int, default=0, help="this file continues a recording: its segment number")
    rec.add_argument("--previous", help="with --segment: the previous segment's file name")
    rec.add_argument("--gap", help="with --segment: what was not recorded, in words")
    rec.set_defaults(func=cmd_record)


def _acl(sub: argparse._SubParsersAction) -> None:
    a = sub.add_parser("acl", help="print the router configuration with the ACL of a graph",
                       description="Print a complete Zenoh router configuration for one run: default deny, "
                       "one user per role, each hub hearing exactly the hubs it observes.")
    add_episode_flags(a)
    a.add_argument("--run", default="run", help="run id (key prefix mrta/<run>)")
    a.add_argument("--credentials-dir", dest="credentials_dir",
                   help="also write the generated credentials there (owner-only); else only the config is printed")
    a.add_argument("--tls", action="store_true",
                   help="make a run CA (ca.pem) and a certificate and key per role (<role>.pem, <role>.key) in "
                   "--credentials-dir; the router listens on tls/, requires clients' certificates and matches "
                   "their common names as well as their passwords")
    a.add_argument("--router-name", dest="router_name", action="append", metavar="NAME",
                   help="with --tls: a host name or address clients reach the router by, in its certificate "
                   "(repeatable; default localhost and 127.0.0.1)")
    a.set_defaults(func=cmd_acl)


COMMANDS = {"router": _router, "world": _world, "hub": _hub, "planner": _planner, "record": _record, "acl": _acl}


def main(args: list[str]) -> int:
    """The role command ``args`` (``mrta <role> ...``), as :func:`comms.cli.main` runs it."""
    return run_command(commands_parser([COMMANDS[args[0]]]).parse_args(args))
