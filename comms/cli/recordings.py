"""``mrta analyze``, ``mrta audit``, ``mrta replay`` and ``mrta plot``: what a recording answers."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from comms.cli.episodes import results_table
from world.config import ConfigError


def _recording(path: str):
    """A recording with its run's description (ConfigError, one line, otherwise); a damaged one is
    recovered as far as it reads (what was lost is in ``problem``)."""
    from comms.recording.read import read

    try:
        exists = Path(path).is_file()
    except (OSError, ValueError):
        exists = False
    if not exists:
        raise ConfigError(f"{path[:200]} does not exist or is not a file")
    rec = read(path)
    if rec.info() is None:
        damage = f"damaged: {rec.problem}; " if rec.problem else ""
        raise ConfigError(f"{path}: no run description can be read ({damage}{len(rec.messages)} message(s) "
                          "recovered, no RunInfo among them)")
    rec.config()  # the recorded configuration must load: every command reads it
    return rec


def cmd_analyze(args: argparse.Namespace) -> int:
    from comms.recording.analysis import analyze

    rec = _recording(args.mcap)
    out = analyze(rec)
    if args.json:
        print(json.dumps(out))
        return 0
    note = out["recording"]
    if not note["complete"]:
        print(f"recording incomplete ({note['problem']}): recovered {note['messages']} messages, "
              f"{note['unreadable']} record(s) unreadable")
    if out["trials_recorded"]:
        out.setdefault("wall_time_s", out["wall_time_per_trial_s"] * out["trials_recorded"])
        results_table(out)
    else:
        print("no trial finished in this recording: per-hub figures below are partial")
    print(f"  {'hub':<5}{'delivered':>10}{'dispatches':>11}{'wasted':>8}{'planning mean':>15}")
    for h, v in out["hubs"].items():
        print(f"  {h:<5}{v.get('delivered', 0):>10.0f}{v.get('dispatches', 0):>11.0f}"
              f"{v.get('wasted_trips_reported', 0):>8.0f}{v['planning_mean_s'] * 1e6:>12.1f} us")
    comm = out["communication"]
    print(f"  hub-to-hub: {comm['hub_to_hub_messages']} messages, {comm['hub_to_hub_bytes']} bytes over "
          f"{sum(1 for e in comm['by_edge'] if 'world' not in (e['from'], e['to']))} edges")
    for kind, v in comm["by_kind"].items():
        print(f"    {kind:<18}{v['messages']:>8} messages {v['bytes']:>10} bytes")
    return 0


def cmd_audit(args: argparse.Namespace) -> int:
    from comms.recording.audit import audit

    rec = _recording(args.mcap)
    report = audit(rec)
    if args.json:
        print(json.dumps({"ok": report.ok, "divergence": report.divergence,
                          "checks": [c.__dict__ for c in report.checks], "recording_problem": rec.problem}))
    else:
        if rec.problem:
            print(f"  note: the recording is damaged ({rec.problem}): what it lost is not audited")
        for c in report.checks:
            print(f"  {'ok  ' if c.ok else 'FAIL'} {c.name}" + (f": {c.detail}" if c.detail else ""))
        if report.divergence:
            print(f"first divergence: {report.divergence}")
        print("audit FAILED" if not report.ok else "audit incomplete: passed on what the damaged recording holds"
              if rec.problem else "audit passed")
    return 0 if report.ok and not rec.problem else 1


def cmd_replay(args: argparse.Namespace) -> int:
    import zenoh

    from comms.bus.acl import client_config
    from comms.bus.node import LINGER
    from comms.bus.session import (
        layered_config,
        open_session,
        role_credentials,
        stop_on_signals,
    )
    from comms.recording.replay import replay

    rec = _recording(args.mcap)
    if not args.speed >= 0 or args.speed == float("inf"):
        raise ConfigError(f"--speed must be a finite number >= 0, not {args.speed}")
    creds = role_credentials(args.credentials)
    stop = stop_on_signals()
    conf: zenoh.Config = layered_config(None, client_config(args.connect, creds))
    with open_session(conf) as session:
        sent = replay(session, rec, speed=args.speed, topics=args.topics, stop=stop)
        time.sleep(LINGER)  # as Node.close: let the last puts leave before the session closes
    print(f"replayed {sent} messages", file=sys.stderr)
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    from comms.recording.plots import draw_map, draw_timeline

    rec = _recording(args.mcap)
    if args.trial < 0:
        raise ConfigError(f"--trial must be 0 or more, not {args.trial}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for path in (draw_map(rec, out, args.trial), draw_timeline(rec, out, args.trial)):
        print(path)
    return 0


def _analyze(sub: argparse._SubParsersAction) -> None:
    an = sub.add_parser("analyze", help="results, per-hub figures and communication cost from a recording",
                        description="Everything from an MCAP recording alone: the run's results (as 'mrta run' "
                        "printed them), deliveries, wasted trips, dispatches and planning time per hub, IBR rounds "
                        "per tick, messages and bytes per message kind and per graph edge. A recording without "
                        "footer (a crashed recorder) is recovered up to its first damaged record.")
    an.add_argument("mcap", help="the recording")
    an.add_argument("--json", action="store_true")
    an.set_defaults(func=cmd_analyze)


def _audit(sub: argparse._SubParsersAction) -> None:
    au = sub.add_parser("audit", help="check that a recording follows from its configuration and decisions",
                        description="Rebuild the world from the recorded configuration and seed, drive it with "
                        "the hubs' recorded decisions and check every recorded report and result, and the "
                        "invariants; exit 1 naming the first divergence.")
    au.add_argument("mcap")
    au.add_argument("--json", action="store_true")
    au.set_defaults(func=cmd_audit)


def _replay(sub: argparse._SubParsersAction) -> None:
    rp = sub.add_parser("replay", help="publish a recording again on a Zenoh router at its recorded pace",
                        description="Publish every recorded message again, under its key, in log-time order.")
    rp.add_argument("mcap")
    rp.add_argument("-e", "--connect", action="append", default=[], required=True, metavar="ENDPOINT")
    rp.add_argument("--credentials", help="file holding 'user:password', if the router asks for one")
    rp.add_argument("--speed", type=float, default=1.0, help="pace factor (2: twice as fast; 0: as fast as possible)")
    rp.add_argument("--topics", help="only keys matching this glob, e.g. 'mrta/*/world/viz/*'")
    rp.set_defaults(func=cmd_replay)


def _plot(sub: argparse._SubParsersAction) -> None:
    pt = sub.add_parser("plot", help="a map and a timeline of a recorded trial, as PNG",
                        description="Draw the map (hubs and sensing circles, packages by outcome, flights) and "
                        "the timeline (packages open, drones away, late packages) of one recorded trial.")
    pt.add_argument("mcap")
    pt.add_argument("--out", default=".", help="folder for the PNG files (default: here)")
    pt.add_argument("--trial", type=int, default=0)
    pt.set_defaults(func=cmd_plot)


COMMANDS = {"analyze": _analyze, "audit": _audit, "replay": _replay, "plot": _plot}
