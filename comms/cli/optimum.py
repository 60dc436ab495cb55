"""``mrta optimum``: per episode, the most packages a clairvoyant fleet could deliver (an upper bound
on every policy's deliveries on the same seeds; world/clairvoyant.py)."""

from __future__ import annotations

import argparse
import json
from typing import Any

from comms.cli import progress_bar
from comms.flags import add_episode_flags, config_from
from world.config import ConfigError
from world.summary import describe


def cmd_optimum(args: argparse.Namespace) -> int:
    config = config_from(args)
    if not args.time_limit > 0:
        raise ConfigError(f"--time-limit must be positive (got {args.time_limit})")
    if args.solver_workers < 1:
        raise ConfigError(f"--solver-workers must be at least 1 (got {args.solver_workers})")
    policies = {}
    for name in [p for p in (args.policies or "").split(",") if p]:
        policies[name] = config_from(args, policy=name)
    try:
        from world.clairvoyant import solve
    except ImportError:
        raise ConfigError("mrta optimum needs OR-Tools: pip install -e '.[optimum]'") from None
    import numpy as np

    from agents import setup
    from comms.local import run_trials

    show = progress_bar("clairvoyant trials")
    answers, packages = [], []
    for trial in range(config.trials):
        world = setup.world(config, trial)
        packages.append(len(world.tasks))
        answers.append(solve(world, config.horizon, time_limit_s=args.time_limit, sensing=not args.ignore_sensing,
                             workers=args.solver_workers, seed=config.seed))
        if show:
            show(trial + 1, config.trials)
    best = np.array([a.delivered for a in answers], float)
    bound = np.array([a.bound for a in answers], float)
    out: dict[str, Any] = describe(config) | {
        "optimum_mean": float(best.mean()),
        "bound_mean": float(bound.mean()),
        "gap_mean": float(np.mean([a.gap for a in answers])),
        "proven_fraction": float(np.mean([a.proven for a in answers])),
        "solve_time_mean_s": float(np.mean([a.solve_time_s for a in answers])),
        "solve_time_max_s": float(np.max([a.solve_time_s for a in answers])),
        "packages_mean": float(np.mean(packages)),
        "time_limit_s": args.time_limit,
        "sensing": not args.ignore_sensing,
        "per_trial": [{"packages": n, "optimum": a.delivered, "bound": a.bound, "proven": a.proven,
                       "solve_time_s": a.solve_time_s, "trips": a.trips} for n, a in zip(packages, answers)],
    }
    out.pop("policy")
    if policies:
        out["policies"] = {}
        for name, policy_config in policies.items():
            results = run_trials(policy_config, workers=args.workers, progress=progress_bar(f"{name} trials"))
            delivered = np.array([r.delivered for r in results], float)
            out["policies"][name] = {
                "delivered_mean": float(delivered.mean()),
                "fraction_of_optimum": float(delivered.sum() / best.sum()) if best.sum() else None,
                "fraction_of_bound": float(delivered.sum() / bound.sum()) if bound.sum() else None,
                "trials_above_bound": int((delivered > bound).sum()),  # 0, or the bound is wrong
            }
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"clairvoyant optimum on {out['graph']} graph, {config.depots} depots, {config.drones} drones, "
          f"{config.trials} trial(s), seed {config.seed}, {args.time_limit:g} s per trial"
          + ("" if out["sensing"] else ", sensing ignored"))
    print(f"  {'delivered (best plan)':<26}{out['optimum_mean']:.2f} of {out['packages_mean']:.2f} packages per trial, "
          f"bound {out['bound_mean']:.2f} (gap {out['gap_mean']:.4f})")
    print(f"  {'proven optimal':<26}{out['proven_fraction']:.0%} of trials; solve time mean "
          f"{out['solve_time_mean_s']:.2f} s, max {out['solve_time_max_s']:.2f} s")
    for name, v in out.get("policies", {}).items():
        print(f"  {name:<26}delivered {v['delivered_mean']:.2f}: {v['fraction_of_optimum']:.4f} of the best plan, "
              f"{v['fraction_of_bound']:.4f} of the bound")
    return 0


def _optimum(sub: argparse._SubParsersAction) -> None:
    o = sub.add_parser("optimum", help="per episode, the most packages a clairvoyant fleet could deliver (CP-SAT)",
                       description="For each trial, knowing every package and every flight time the world would "
                       "draw, the most packages the fleet could deliver in time (OR-Tools CP-SAT: optional "
                       "intervals per drone and package, no overlap per drone): the best plan, its proven "
                       "bound and the gap, under a time limit per trial. An upper bound on every policy's "
                       "deliveries on the same seeds (world/clairvoyant.py).")
    add_episode_flags(o)
    o.add_argument("--time-limit", type=float, default=10.0, dest="time_limit", metavar="SECONDS",
                   help="solver time per trial (default 10); past it, the best plan and the bound so far")
    o.add_argument("--solver-workers", type=int, default=1, dest="solver_workers",
                   help="CP-SAT search threads per trial (default 1)")
    o.add_argument("--ignore-sensing", action="store_true", dest="ignore_sensing",
                   help="let any hub serve any reachable package (a looser bound: what sensing costs)")
    o.add_argument("--policies", help="also run these policies (comma-separated) on the same seeds and give "
                   "their deliveries as fractions of the best plan and of the bound")
    o.add_argument("--workers", type=int, help="processes for the policies' trials (default: one per core)")
    o.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    o.set_defaults(func=cmd_optimum)


COMMANDS = {"optimum": _optimum}
