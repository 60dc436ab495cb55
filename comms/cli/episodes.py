"""``mrta simulate``, ``mrta run`` and ``mrta compare``: trials of configurations, in-process or deployed."""

from __future__ import annotations

import argparse
import gc
import json
import signal
import sys
import time
from pathlib import Path
from typing import Any

from agents.registry import decentralised, names, spec
from comms.cli import add_cluster_flag, executor_from, progress_bar
from comms.flags import add_episode_flags, add_run_flags, config_from
from world.config import ConfigError
from world.summary import batch_output, describe


def cmd_simulate(args: argparse.Namespace) -> int:
    from comms.local import run_trials

    config = config_from(args)
    with executor_from(args) as executor:
        started = time.perf_counter()
        results = run_trials(config, executor=executor, progress=progress_bar(f"{config.policy} trials"))
    out = batch_output(config, results, time.perf_counter() - started, iterative=spec(config.policy).iterative)
    if args.per_package:
        out["outcomes"] = [[[o.task, o.delivered, o.drone] for o in r.outcomes] for r in results]
    if args.json:
        print(json.dumps(out))
        return 0
    results_table(out)
    return 0


def results_table(out: dict[str, Any]) -> None:
    us = lambda s: "-" if s is None else f"{s * 1e6:.1f} us"  # noqa: E731
    print(f"{out['policy']} on {out['graph']} graph (gamma {out['gamma']}), {out['depots']} depots, "
          f"{out['drones']} drones, p_new {out['p_new']}, window {out['window']:g}, {out['trials']} trial(s), "
          f"seed {out['seed']}")
    rows = [
        ("fraction late", f"{out['frac_late_mean']:.4f} +/- {out['frac_late_sem']:.4f} (s.e.)"),
        ("packages per trial", f"{out['tasks_mean']:.1f} (delivered {out['delivered_mean']:.1f}, "
                               f"wasted trips {out['wasted_trips_mean']:.2f})"),
        ("time per planning step", f"mean {us(out['step_time_mean_s'])}, median {us(out['step_time_median_s'])}, "
                                   f"p95 {us(out['step_time_p95_s'])}"
                                   + ("" if out.get("busy_step_share") is None else
                                      f"; median of the {out['busy_step_share']:.0%} at which some hub took a turn "
                                      f"{us(out['step_time_busy_median_s'])}")),
        ("IBR rounds per step", "-" if out["ibr_rounds_mean"] is None
         else f"mean {out['ibr_rounds_mean']:.2f}, max {out['ibr_rounds_max']}"),
        *([("W / W* per step", f"mean {out['poa_mean']:.4f}, p5 {out['poa_p5']:.4f}, min {out['poa_min']:.4f} "
                                  f"over {out['poa_steps']} steps (bound {out['poa_bound']:.3f})")]
          if out.get("poa_mean") is not None else []),
        *([("graph schedule", f"{len(out['graph_periods'])} periods, gamma over time mean {out['gamma_mean']:.2f} "
                              f"(per period: {' '.join(str(p['gamma']) for p in out['graph_periods'])})")]
          if out.get("graph_periods") else []),
        ("wall time per trial", f"{out['wall_time_per_trial_s'] * 1e3:.1f} ms ({out['wall_time_s']:.1f} s in all)"),
    ]
    switches = [k for k, on in out.get("reference", {}).items() if on]
    if switches:
        rows.insert(0, ("reference behaviours", ", ".join(switches)))
    for name, value in rows:
        print(f"  {name:<24}{value}")


def cmd_run(args: argparse.Namespace) -> int:
    from comms.deploy.deployment import DeployError, Deployment

    config = config_from(args)
    started = time.perf_counter()
    show = progress_bar("ticks")
    total = config.trials * config.horizon

    def progress(trial: int, t: int) -> None:
        if show:
            show(trial * config.horizon + t + 1, total)

    from comms.faults.plan import load_plan

    faults = load_plan(args.faults) if args.faults else None
    if faults is not None:
        try:
            faults.check_hubs(config.depots)
        except ValueError as e:
            raise ConfigError(str(e)) from None
    if args.sites > 1 and not args.tls:
        raise ConfigError("--sites needs --tls (the routers know each other by their certificates)")
    if not 1 <= args.sites <= config.depots:
        raise ConfigError(f"--sites must be 1..{config.depots} (at least one hub per site), not {args.sites}")
    deployment = Deployment(config, logs=Path(args.logs), round_timeout=args.round_timeout, realtime=args.realtime,
                            live_port=args.live_port if args.live else None, faults=faults, tls=args.tls,
                            sites=args.sites)
    previous = signal.signal(signal.SIGINT, lambda signum, frame: deployment.interrupted.set())
    try:
        with deployment:
            gc.freeze()  # as every role does once it is set up (comms.bus.hub_node.main says why)
            if deployment.live is not None:
                print(f"mrta run: Foxglove live view on ws://127.0.0.1:{deployment.live.port} "
                      "(open it in Foxglove: topics /map/hubs and /map/run)", file=sys.stderr)
            results = [m.core() for m in deployment.results(progress)]
            faulty = faulty_hubs(deployment)
    except DeployError as e:
        print(f"mrta run: error: {e}", file=sys.stderr)
        return 1
    finally:
        signal.signal(signal.SIGINT, previous)
    if deployment.interrupted.is_set():  # while the processes stopped, after their results
        raise KeyboardInterrupt
    out = batch_output(config, results, time.perf_counter() - started, iterative=spec(config.policy).iterative)
    out["run"] = deployment.run
    out["mcap"] = str(deployment.mcap)
    if faults is not None:
        out["segments"] = [str(p) for p in deployment.segments]
    if args.per_package:
        out["outcomes"] = [[[o.task, o.delivered, o.drone] for o in r.outcomes] for r in results]
    if faulty:
        out["faulty_hubs"] = {str(h): why for h, why in faulty.items()}
    if args.json:
        print(json.dumps(out))
    else:
        results_table(out)
        print(f"  {'world loop':<24}{out['ticks_per_s']:.0f} ticks/s")
        print(f"  {'recording':<24}{out['mcap']}")
    for h, why in faulty.items():
        print(f"mrta run: hub {h} was taken out of the run: {why}", file=sys.stderr)
    from comms.bus.acl import WORLD

    world = deployment.processes[WORLD]
    if (code := world.popen.poll()) != 0:  # it published every result, but did not end well after them
        print(f"mrta run: error: the world exited with status {code} after its results (see {world.log}): "
              f"{world.tail()}", file=sys.stderr)
        return 1
    return 2 if faulty else 0


def faulty_hubs(deployment) -> dict[int, str]:
    """Hubs whose process ended with status 2 during the run (its policy failed), with its one line."""
    from comms.bus.acl import hub_role

    out = {}
    for h in deployment.hubs:
        proc = deployment.processes[hub_role(h)]
        if proc.popen.poll() == 2:
            lines = [line for line in proc.log.read_text().splitlines() if line.startswith(f"hub {h}: error: ")]
            out[h] = lines[-1].removeprefix(f"hub {h}: error: ") if lines else f"exited with status 2 (see {proc.log})"
    return out


def cmd_compare(args: argparse.Namespace) -> int:
    from comms.local import run_trials
    from world.summary import paired_difference, summarize

    base = config_from(args)
    policies = args.policies.split(",")
    configs = {name: config_from(args, policy=name) for name in policies}  # every one valid before any trial
    with executor_from(args) as executor:
        rows = {name: summarize(run_trials(config, executor=executor, progress=progress_bar(f"{name} trials")))
                for name, config in configs.items()}
    pairs = {
        f"{a}-{b}": paired_difference(rows[a]["frac_late"], rows[b]["frac_late"])
        for i, a in enumerate(policies) for b in policies[i + 1:]
    }
    out = describe(base) | {"policies": {n: {k: v for k, v in r.items() if k != "frac_late"} for n, r in rows.items()},
                            "paired_frac_late_difference": pairs}
    out.pop("policy")
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"{base.trials} trials on common random numbers (seed {base.seed}), graph {base.graph}, "
          f"{base.depots} depots, {base.drones} drones")
    print(f"  {'policy':<11}{'frac late':>10}{'s.e.':>9}{'step mean':>12}{'busy median':>13}")
    for n, r in rows.items():
        busy = r["step_time_busy_median_s"] or 0.0
        print(f"  {n:<11}{r['frac_late_mean']:>10.4f}{r['frac_late_sem']:>9.4f}"
              f"{r['step_time_mean_s'] * 1e6:>9.1f} us{busy * 1e6:>10.1f} us")
    print("  (busy median: of the steps at which some hub took a turn; a step at which none could counts 0 "
          "in the mean)")
    print("  paired differences of fraction late (same seeds):")
    for k, d in pairs.items():
        print(f"    {k:<20}{d['mean']:+.4f}  95% CI [{d['ci95_low']:+.4f}, {d['ci95_high']:+.4f}]")
    return 0


def _simulate(sub: argparse._SubParsersAction) -> None:
    s = sub.add_parser("simulate", help="run trials in this process (hubs on an in-memory bus)",
                       description="Run trials of one configuration in-process; each hub plans from what the "
                       "communication graph lets it hear. Trials are spread over the cores.")
    add_episode_flags(s)
    s.add_argument("--workers", type=int, help="processes for the trials (default: one per core)")
    add_cluster_flag(s)
    s.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    s.add_argument("--per-package", action="store_true", dest="per_package",
                   help="with --json: add 'outcomes', per trial [package, delivered, drone] for every package")
    s.set_defaults(func=cmd_simulate)


def _run(sub: argparse._SubParsersAction) -> None:
    r = sub.add_parser(
        "run", help="the same trials as separate processes on a Zenoh router (hubs, world, recorder)",
        description="Start a Zenoh router (with access control derived from the communication graph), a "
        "recorder writing every message to logs/<run>.mcap, one process per hub and the world; run the "
        "trials in lockstep; print the same results as 'mrta simulate' plus the recording's path; stop "
        "every process. A global-view policy (scoba) runs as one fleet planner process that hears every "
        "hub's sensed packages and idle drones: the one deliberately centralised role, allowed only "
        "under the complete graph.")
    add_episode_flags(r)
    add_run_flags(r)
    r.set_defaults(func=cmd_run)


def _compare(sub: argparse._SubParsersAction) -> None:
    c = sub.add_parser("compare", help="several policies on the same seeds, with paired differences",
                       description="Run the same trials (common random numbers) for several policies and "
                       "report each one's fraction late and the paired differences with 95%% intervals.")
    add_episode_flags(c)
    c.add_argument("--policies", default=",".join(decentralised()),
                   help=f"comma-separated, each one of {', '.join(names())} or package.module:Name "
                   f"(default {','.join(decentralised())})")
    c.add_argument("--workers", type=int, help="processes for the trials (default: one per core)")
    add_cluster_flag(c)
    c.add_argument("--json", action="store_true")
    c.set_defaults(func=cmd_compare)


COMMANDS = {"simulate": _simulate, "run": _run, "compare": _compare}
