"""``mrta graph``, ``mrta bench``, ``mrta sweep`` and ``mrta report``: graphs, timings, and the paper's
figures and claims."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from agents.registry import decentralised, load_config, spec
from comms.cli import add_cluster_flag, executor_from, progress_bar
from world import graphs
from world.config import ConfigError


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
    from comms import bench

    names = args.policies or ("ibr" if args.deploy else ",".join(decentralised()))
    policies = [spec(name).name for name in names.split(",")]
    try:
        configs = [(int(d), int(n)) for d, n in (c.split("/") for c in args.configs.split(","))]
    except ValueError:
        raise ConfigError(f"--configs {args.configs!r}: expected depots/drones, comma-separated") from None
    for depots, drones in configs:
        load_config(policy=policies[0], depots=depots, drones=drones)
    if args.trials < 1 or args.repeats < 1 or args.reference_cmd == "":
        raise ConfigError("--trials and --repeats must be at least 1, --reference-cmd not empty")
    show = (lambda line: print(line, file=sys.stderr, flush=True)) if sys.stderr.isatty() else None
    if args.deploy:
        return bench.deploy_main(policies=policies, as_json=args.json, configs=configs, repeats=args.repeats,
                                 progress=show)
    return bench.main(trials=args.trials, policies=policies, as_json=args.json, configs=configs,
                      repeats=args.repeats, reference_cmd=args.reference_cmd, progress=show)


def cmd_sweep(args: argparse.Namespace) -> int:
    from comms.experiments.run import run_sweep
    from comms.experiments.sweep import load_sweep

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {args.out} is not a folder")
    sweep = load_sweep(args.sweep)
    label = sweep.name + (" (quick)" if args.quick else "")
    with executor_from(args) as executor:
        done = run_sweep(sweep, out, quick=args.quick, executor=executor, progress=progress_bar(f"{label} trials"))
    if args.json:
        print(json.dumps(done.to_json()))
        return 0
    print(f"{label}: {done.cells} cells, {done.configurations} configurations: {done.run} run "
          f"({done.trials_run} trials), {done.cached} cached; {done.wall_time_s:.1f} s")
    if done.written:
        print(f"  wrote {out / done.csv} ({done.rows} rows), " + ", ".join(str(out / f) for f in done.figures))
    else:
        print("  up to date: nothing written")
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from comms.experiments.report import write_report

    folder = Path(args.dir)
    if not folder.is_dir():
        raise ConfigError(f"{args.dir} is not a folder")
    path, claims, of_optimum = write_report(folder)
    counts = {h: sum(c.holds == h for c in claims) for h in ("yes", "partly", "no")}
    if args.json:
        print(json.dumps({"report": str(path), "counts": counts,
                          "claims": [{"sweep": c.figure, "ties": c.ties, "claim": c.claim, "rule": c.rule,
                                      "measured": c.measured, "holds": c.holds} for c in claims],
                          "of_optimum": of_optimum}))
        return 0
    print(f"wrote {path}: {len(claims)} claims, {counts['yes']} hold, {counts['partly']} partly, {counts['no']} do not")
    for c in claims:
        print(f"  {c.holds:<7}{c.figure}: {c.claim}")
    for e in of_optimum:
        print(f"  {e['sweep']} {e['panel']} {e['value']} {e['policy']} on {e['graph']} ({e['ties']}): delivered "
              f"{e['fraction_mean']:.3f} [{e['fraction_ci95_low']:.3f}, {e['fraction_ci95_high']:.3f}] of the "
              f"clairvoyant optimum, {e['proven_fraction']:.0%} proven")
    return 0


def _graph(sub: argparse._SubParsersAction) -> None:
    g = sub.add_parser("graph", help="print a communication graph's edges and gamma",
                       description="Print which hubs each hub observes, and the information group number gamma.")
    g.add_argument("--graph", default="complete", help="complete, star, ring, empty, gammaK or an edge-list file")
    g.add_argument("--depots", type=int, default=5, help="number of hubs (default 5)")
    g.add_argument("--undirected", action="store_true")
    g.add_argument("--json", action="store_true")
    g.set_defaults(func=cmd_graph)


def _bench(sub: argparse._SubParsersAction) -> None:
    b = sub.add_parser("bench", help="time per planning step and per trial, as same-run ratios",
                       description="Benchmark: per configuration and policy, --repeats interleaved repeats of "
                       "the trials as 'mrta simulate --workers 1' runs them, of the plain loop of the same model "
                       "(IBR; comms/plain.py) and of --reference-cmd if given; prints medians [min-max] over the "
                       "repeats of the time per planning step (all hubs of one tick) and per trial, their ratios "
                       "measured in this run, and the machine's load. The paper's code's figures recorded on "
                       "another day are printed apart, labelled, and divided into nothing.")
    b.add_argument("--trials", type=int, default=20, help="trials per repeat (default 20)")
    b.add_argument("--repeats", type=int, default=5, help="interleaved repeats per row (default 5)")
    b.add_argument("--configs", default="5/15,5/50,10/100",
                   help="depots/drones, comma-separated (default 5/15,5/50,10/100)")
    b.add_argument("--reference-cmd", dest="reference_cmd", metavar="CMD",
                   help="a shell command to time in the same repeats (for example the paper's code); {depots}, "
                   "{drones}, {policy} and {trials} are replaced; it must run that many trials; if its last "
                   "line of output is a JSON object with step_mean_s, the step ratio is printed too")
    b.add_argument("--policies", help="comma-separated (default "
                   f"{','.join(decentralised())}; with --deploy: ibr)")
    b.add_argument("--deploy", action="store_true",
                   help="instead: 'mrta run' (one trial per run, map topics on and off, --repeats interleaved "
                   "runs per row): ticks per second of the world's loop against 'mrta simulate', and the "
                   "seconds from its start to its results")
    b.add_argument("--json", action="store_true")
    b.set_defaults(func=cmd_bench)


def _sweep(sub: argparse._SubParsersAction) -> None:
    sw = sub.add_parser("sweep", help="run one of the paper's figures' sweeps: CSV, figure (PNG, SVG), cached per cell",
                        description="Run every cell of a sweep file (trials over all cores), caching each finished "
                        "cell so that an interrupted sweep resumes where it stopped; write OUT/<name>.csv (one row "
                        "per cell and trial), the figure OUT/<name>.png and .svg, and OUT/<name>.sweep.json. A sweep "
                        "file with clairvoyant = true also solves every trial's world for the most packages a "
                        "clairvoyant fleet could deliver (once per distinct world, clairvoyant_time_limit_s per trial; "
                        "columns optimum, optimum_bound, optimum_proven, optimum_solve_time_s), paired per trial "
                        "with every cell on that world.")
    sw.add_argument("sweep", metavar="FILE.toml",
                    help="a sweep file, or a shipped sweep's name: fig3, fig4, fig5, poa, optimum, ...")
    sw.add_argument("--out", required=True, metavar="DIR", help="folder for the results and the cache")
    sw.add_argument("--quick", action="store_true",
                    help="few trials and a shorter horizon (the sweep's [quick]), "
                    "with its own cache and <name>-quick.* files")
    sw.add_argument("--workers", type=int, help="processes for the trials (default: one per core)")
    add_cluster_flag(sw)
    sw.add_argument("--json", action="store_true", help="print what was done as one JSON object")
    sw.set_defaults(func=cmd_sweep)


def _report(sub: argparse._SubParsersAction) -> None:
    rpt = sub.add_parser("report", help="the paper's claims against the sweeps in a folder, as Markdown",
                         description="Write DIR/report.md from the sweeps found in DIR or its subfolders: each of the "
                         "paper's claims with the measured figures and whether it holds, paired comparisons "
                         "on common random numbers (mean difference and 95%% interval), and for a sweep run with "
                         "clairvoyant = true each cell's deliveries as a fraction of its trials' clairvoyant optima.")
    rpt.add_argument("dir", metavar="DIR", help="the --out folder of 'mrta sweep' (or a folder of such folders)")
    rpt.add_argument("--json", action="store_true", help="print what was written as one JSON object: 'report' "
                     "(its path), 'counts', 'claims' and 'of_optimum' (per tie rule and cell of a sweep run with "
                     "clairvoyant = true: deliveries as a fraction of the clairvoyant optimum, mean and 95%% interval "
                     "over the trials)")
    rpt.set_defaults(func=cmd_report)


COMMANDS = {"graph": _graph, "bench": _bench, "sweep": _sweep, "report": _report}
