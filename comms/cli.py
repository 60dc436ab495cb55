"""The ``mrta`` command line: argument parsing and printing only; the work is done elsewhere."""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

from comms import graphs
from world.config import ConfigError, SimulationConfig, load

EXIT_USAGE = 2


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2 (argparse would print the usage too)
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def _progress(label: str):
    if not sys.stderr.isatty():
        return None
    started = time.monotonic()

    def show(done: int, total: int) -> None:
        width = 30
        filled = width * done // total
        elapsed = time.monotonic() - started
        eta = elapsed / done * (total - done) if done else 0.0
        sys.stderr.write(f"\r{label} [{'#' * filled}{'.' * (width - filled)}] {done}/{total}"
                         f"  {elapsed:5.1f}s elapsed, {eta:5.1f}s left")
        if done == total:
            sys.stderr.write("\n")
        sys.stderr.flush()

    return show


def add_episode_flags(p: argparse.ArgumentParser) -> None:
    """The flags of one configuration (shared by every command that runs episodes)."""
    g = p.add_argument_group("configuration (defaults: the paper's default configuration)")
    g.add_argument("--config", metavar="FILE.toml", help="TOML file with any of the settings below; flags override it")
    g.add_argument("--policy", choices=["ibr", "edd", "hungarian"], help="allocation policy (default ibr)")
    g.add_argument("--graph", help="communication graph: complete, star, ring, empty, gammaK (edge-removal "
                   "series, K = 1..H), or a file of edges 'h1 h2' (h1 observes h2) (default complete)")
    g.add_argument("--undirected", action="store_true", default=None, help="add every edge's reverse")
    g.add_argument("--depots", type=int, choices=[5, 6, 10], help="number of hubs (default 5)")
    g.add_argument("--drones", type=int, help="number of drones, split evenly over the hubs (default 15)")
    g.add_argument("--p-new", type=float, dest="p_new", help="probability of a new package per step (default 0.5)")
    g.add_argument("--window", type=float, help="nominal service window w in minutes (default 30)")
    g.add_argument("--horizon", type=int, help="steps T of one minute (default 200)")
    g.add_argument("--arrivals-until", type=int, dest="arrivals_until",
                   help="new packages arrive only while t < this (default 100)")
    g.add_argument("--conflict", choices=["nominal", "low", "mid", "high"],
                   help="package box: the depot count's nominal box, or a spatial-conflict level (default nominal)")
    g.add_argument("--init", type=int, help="initial packages (default ceil(1.5 x drones))")
    g.add_argument("--spread", choices=["std", "half-width"],
                   help="how mu/3 is read for travel times: standard deviation (paper, default) or half-width")
    g.add_argument("--planner-spread", dest="planner_spread", choices=["std", "half-width"],
                   help="the policies' reading of mu/3 (default: the world's; 'half-width' is the reference planner)")
    g.add_argument("--welfare", choices=["max", "at-least-one"],
                   help="IBR local welfare: the paper's max over drones (default) or the reference's at-least-one")
    g.add_argument("--trials", type=int, help="number of trials, seeds derived from --seed (default 1)")
    g.add_argument("--seed", type=int, help="base seed (default 0)")


def config_from(args: argparse.Namespace) -> SimulationConfig:
    names = SimulationConfig.model_fields
    return load(args.config, **{k: v for k, v in vars(args).items() if k in names})


def describe(config: SimulationConfig) -> dict[str, Any]:
    g = config.comm_graph()
    return {
        "policy": config.policy,
        "graph": config.graph + (" (undirected)" if config.undirected else ""),
        "gamma": graphs.gamma(g),
        "depots": config.depots,
        "drones": config.drones,
        "trials": config.trials,
        "seed": config.seed,
        "p_new": config.p_new,
        "window": config.window,
        "horizon": config.horizon,
        "conflict": config.conflict.value,
        "init": config.initial_packages,
    }


def cmd_simulate(args: argparse.Namespace) -> int:
    from comms.local import run_trials
    from world.summary import summarize

    config = config_from(args)
    started = time.perf_counter()
    results = run_trials(config, workers=args.workers, progress=_progress(f"{config.policy} trials"))
    wall = time.perf_counter() - started
    out = describe(config) | summarize(results)
    rounds_mean, rounds_max = out.pop("rounds_mean"), out.pop("rounds_max")
    is_ibr = config.policy == "ibr"
    out["ibr_rounds_mean"] = rounds_mean if is_ibr else None
    out["ibr_rounds_max"] = rounds_max if is_ibr else None
    out["wall_time_per_trial_s"] = sum(r.wall_time for r in results) / len(results)
    out["wall_time_s"] = wall
    if args.json:
        print(json.dumps(out))
        return 0
    us = lambda s: "-" if s is None else f"{s * 1e6:.1f} us"  # noqa: E731
    print(f"{out['policy']} on {out['graph']} graph (gamma {out['gamma']}), {out['depots']} depots, "
          f"{out['drones']} drones, p_new {out['p_new']}, window {out['window']:g}, {out['trials']} trial(s), seed {out['seed']}")
    rows = [
        ("fraction late", f"{out['frac_late_mean']:.4f} +/- {out['frac_late_sem']:.4f} (s.e.)"),
        ("packages per trial", f"{out['tasks_mean']:.1f} (delivered {out['delivered_mean']:.1f}, "
                               f"wasted trips {out['wasted_trips_mean']:.2f})"),
        ("time per planning step", f"mean {us(out['step_time_mean_s'])}, median {us(out['step_time_median_s'])}, "
                                   f"p95 {us(out['step_time_p95_s'])}"),
        ("IBR rounds per step", "-" if out["ibr_rounds_mean"] is None
         else f"mean {out['ibr_rounds_mean']:.2f}, max {out['ibr_rounds_max']}"),
        ("wall time per trial", f"{out['wall_time_per_trial_s'] * 1e3:.1f} ms ({wall:.1f} s in all)"),
    ]
    for name, value in rows:
        print(f"  {name:<24}{value}")
    return 0


def cmd_graph(args: argparse.Namespace) -> int:
    g = graphs.build(args.graph, args.depots, make_undirected=args.undirected)
    edges = sorted(g.edges)
    out = {"graph": args.graph, "undirected": args.undirected, "hubs": args.depots,
           "gamma": graphs.gamma(g), "edges": [list(e) for e in edges],
           "observes": {str(h): sorted(g.successors(h)) for h in sorted(g.nodes)}}
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"{args.graph}{' (undirected)' if args.undirected else ''} over {args.depots} hubs: "
          f"{len(edges)} edges, gamma = {out['gamma']}")
    for h in sorted(g.nodes):
        seen = ", ".join(map(str, sorted(g.successors(h)))) or "nobody"
        print(f"  hub {h} observes {seen}")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from comms.bench import main as bench_main

    return bench_main(trials=args.trials, policies=args.policies.split(","), as_json=args.json)


def cmd_compare(args: argparse.Namespace) -> int:
    from comms.local import run_trials
    from world.summary import paired_difference, summarize

    base = config_from(args)
    policies = args.policies.split(",")
    rows = {}
    for name in policies:
        config = base.model_copy(update={"policy": name})
        SimulationConfig.model_validate(config.model_dump())
        rows[name] = summarize(run_trials(config, workers=args.workers, progress=_progress(f"{name} trials")))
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
    print(f"  {'policy':<11}{'frac late':>10}{'s.e.':>9}{'step mean':>12}{'step median':>13}")
    for n, r in rows.items():
        print(f"  {n:<11}{r['frac_late_mean']:>10.4f}{r['frac_late_sem']:>9.4f}"
              f"{r['step_time_mean_s'] * 1e6:>9.1f} us{r['step_time_median_s'] * 1e6:>10.1f} us")
    print("  paired differences of fraction late (same seeds):")
    for k, d in pairs.items():
        print(f"    {k:<20}{d['mean']:+.4f}  95% CI [{d['ci95_low']:+.4f}, {d['ci95_high']:+.4f}]")
    return 0


def parser() -> argparse.ArgumentParser:
    p = _Parser(prog="mrta", description="Decentralized dynamic multi-robot task allocation: drones at hubs "
                "deliver packages with time windows under stochastic travel times and communication limits.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    s = sub.add_parser("simulate", help="run trials in this process (hubs on an in-memory bus)",
                       description="Run trials of one configuration in-process; each hub plans from what the "
                       "communication graph lets it hear. Trials are spread over the cores.")
    add_episode_flags(s)
    s.add_argument("--workers", type=int, help="processes for the trials (default: one per core)")
    s.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    s.set_defaults(func=cmd_simulate)

    c = sub.add_parser("compare", help="several policies on the same seeds, with paired differences",
                       description="Run the same trials (common random numbers) for several policies and "
                       "report each one's fraction late and the paired differences with 95%% intervals.")
    add_episode_flags(c)
    c.add_argument("--policies", default="ibr,edd,hungarian", help="comma-separated (default ibr,edd,hungarian)")
    c.add_argument("--workers", type=int, help="processes for the trials (default: one per core)")
    c.add_argument("--json", action="store_true")
    c.set_defaults(func=cmd_compare)

    g = sub.add_parser("graph", help="print a communication graph's edges and gamma",
                       description="Print which hubs each hub observes, and the information group number gamma.")
    g.add_argument("--graph", default="complete", help="complete, star, ring, empty, gammaK or an edge-list file")
    g.add_argument("--depots", type=int, default=5, help="number of hubs (default 5)")
    g.add_argument("--undirected", action="store_true")
    g.add_argument("--json", action="store_true")
    g.set_defaults(func=cmd_graph)

    b = sub.add_parser("bench", help="time per planning step and per trial, beside the paper's code",
                       description="Benchmark: mean and median time per planning step (all hubs of one tick) "
                       "and wall time per trial at 5 depots/15 drones and 10 depots/100 drones, with the "
                       "reference code's figures and the speed-up.")
    b.add_argument("--trials", type=int, default=20, help="trials per configuration (default 20)")
    b.add_argument("--policies", default="ibr,edd,hungarian")
    b.add_argument("--json", action="store_true")
    b.set_defaults(func=cmd_bench)
    return p


def main(argv: list[str] | None = None) -> int:
    p = parser()
    args = p.parse_args(argv)
    try:
        return args.func(args)
    except (ConfigError, graphs.GraphError) as e:
        print(f"mrta {args.command}: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("mrta: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
