"""``mrta check-policy``: the conformance suite (:mod:`comms.conformance`) run on anyone's policy."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Mapping

from agents.policy import PolicyError
from agents.registry import load_config, spec
from comms.flags import policy_ref


def cmd_check_policy(args: argparse.Namespace) -> int:
    from comms import conformance

    config = load_config(None, policy=args.policy, seed=args.seed)
    if args.trials < 1:
        from world.config import ConfigError

        raise ConfigError(f"--trials must be at least 1, not {args.trials}")
    checks = [c for c in conformance.CHECKS if not (c.deploys and args.no_deploy)]
    results = []
    for check in checks:
        if sys.stderr.isatty():
            sys.stderr.write(f"\rchecking: {check.title} ...\033[K")
            sys.stderr.flush()
        results.append(conformance.run_check(check, config))
    if sys.stderr.isatty():
        sys.stderr.write("\r\033[K")
    passed = all(r.passed is not False for r in results)
    times: Mapping[str, Mapping[str, float | None]]
    try:
        times = conformance.step_times(config, args.trials)
        untimed = None
    except PolicyError as e:
        times, untimed = {k: {"step_time_mean_s": None, "frac_late_mean": None} for k in ("policy", "ibr")}, str(e)
    mine, ibr = times["policy"]["step_time_mean_s"], times["ibr"]["step_time_mean_s"]
    out = {
        "policy": args.policy, "name": spec(args.policy).policy.name, "seed": args.seed, "passed": passed,
        "checks": [{"check": r.check.key, "title": r.check.title, "passed": r.passed, "detail": r.detail,
                    "seconds": r.seconds} for r in results],
        "trials": args.trials,
        "step_time_mean_s": mine, "ibr_step_time_mean_s": ibr,
        "step_time_ratio_to_ibr": mine / ibr if mine is not None and ibr else None,
        "frac_late_mean": times["policy"]["frac_late_mean"], "ibr_frac_late_mean": times["ibr"]["frac_late_mean"],
        "timing_error": untimed,
    }
    if args.json:
        print(json.dumps(out))
        return 0 if passed else 1
    print(f"mrta check-policy {args.policy} (name {out['name']!r}, seed {args.seed})")
    width = max(len(c.title) for c in conformance.CHECKS)
    for r in results:
        verdict = {True: "pass", False: "FAIL", None: "n/a"}[r.passed]
        print(f"  {r.check.title:<{width}}  {verdict:<4}  {r.seconds:5.1f} s  {r.detail}")
    us = lambda s: "-" if s is None else f"{s * 1e6:.1f} us"  # noqa: E731
    ratio = out["step_time_ratio_to_ibr"]
    if untimed is not None:
        print(f"  time per planning step: not measured ({untimed})")
    else:
        print(f"  time per planning step, {args.trials} trial(s), same seeds, this process: {us(mine)} "
              f"(IBR {us(ibr)}{'' if ratio is None else f', ratio {ratio:.2f}'}); fraction late "
              f"{out['frac_late_mean']:.4f} (IBR {out['ibr_frac_late_mean']:.4f})")
    print(f"  {'all checks passed' if passed else 'some checks FAILED'}")
    return 0 if passed else 1


def _check_policy(sub: argparse._SubParsersAction) -> None:
    c = sub.add_parser(
        "check-policy", help="run the conformance suite every built-in policy passes on a policy",
        description="Check a policy (a name, or package.module:Name for one from outside the package) against "
        "the protocol (agents/policy.py): its attributes and answers, determinism for a seed, only idle drones "
        "dispatched and each once, only toward sensed, reachable, available packages, if it declares settles, "
        "its answers handed back unchanged and the same outcomes when hubs keep settled proposals, the same "
        "outcomes in-process and over Zenoh (a short deployed run on loopback), and, if it declares centralisable, "
        "decentralised equal to centralised when every hub sees everything under the complete graph; then its "
        "time per planning step beside IBR's on the same seeds. Exit status 0: every check passed; 1: some "
        "failed; 2: the policy cannot be loaded or is not a policy.")
    c.add_argument("policy", type=policy_ref, metavar="POLICY", help="a policy name or package.module:Name")
    c.add_argument("--seed", type=int, default=0, help="base seed (default 0)")
    c.add_argument("--trials", type=int, default=5, help="trials for the timing beside IBR (default 5)")
    c.add_argument("--no-deploy", action="store_true", dest="no_deploy",
                   help="skip the deployed run over Zenoh (the other checks run in this process)")
    c.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    c.set_defaults(func=cmd_check_policy)


COMMANDS = {"check-policy": _check_policy}
