"""``mrta report DIR``: the paper's claims against the sweeps found in DIR, as Markdown beside the
figures (``DIR/report.md``), and, for a sweep run with ``clairvoyant = true``, each cell's deliveries as
a fraction of its trials' clairvoyant optima."""

from __future__ import annotations

import os
from dataclasses import asdict
from pathlib import Path
from typing import Any, NamedTuple

from agents import registry
from comms.experiments import ablation, claims, rows, stats
from comms.experiments.run import find_runs
from comms.experiments.sweep import Sweep, SweepError
from world.optimum import poa_bound

REPORT = "report.md"


def _table(entries: list[dict[str, str]]) -> list[str]:
    if not entries:
        return []
    header = list(entries[0])
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(e.get(h, "").replace("|", "\\|") for h in header) + " |" for e in entries]
    return lines + [""]


def _run_line(meta: dict[str, Any]) -> str:
    d = meta["definition"]
    trials = d["quick"]["trials"] if meta["quick"] else d["trials"]
    quick = (f" **Quick run** (`--quick`: horizon {d['quick']['horizon']},"
             f" arrivals until {d['quick']['arrivals_until']}),"
             " not the paper's protocol." if meta["quick"] else "")
    return (f"{trials} trials per cell, seed {d['seed']}; {meta['cells']} cells, {meta['configurations']} distinct "
            f"configurations, {meta['rows']} rows in `{meta['csv']}`. Last `mrta sweep`: {meta['run']} configurations "
            f"run, {meta['cached']} from the cache,"
            f" {meta['wall_time_s']:.0f} s wall time on {meta['cpus']} cores.{quick}")


def _ablation_sections(sweep, full: list[dict[str, Any]]) -> list[str]:
    by_rule = {t: ablation.Ablation(sweep, rows.under_rule(full, t)) for t in sweep.ties}
    a = by_rule[sweep.ties[0]]
    return [
        "### Every switch on against the paper's code", "",
        "The paper's code's figures (reference notes: the interleaved measurement, then the earlier one) against "
        "this project with every reference switch on, under each tie rule the sweep ran; 'within the CI': inside "
        "the 95 % interval of the mean. The share is of the gap between the paper's text here (same rule) and the "
        "first figure.", "",
        *_table(ablation.all_on_table(by_rule)),
        "### The cumulative step closest to the paper's code", "",
        *_table(ablation.best_step_table(by_rule)),
        f"Tables below: tie rule `{sweep.ties[0]}`.", "",
        "### Each switch alone: change in the fraction late against the paper's text (paired, mean [95% CI])", "",
        "'(not read)': the policy never reads the switch; its cell is the paper's text's.", "",
        *_table(ablation.alone_table(a)),
        "### Switches added one after another: fraction late, the step's paired change [95% CI] and its share "
        "of the gap to the paper's code", "",
        *_table(ablation.cumulative_table(a)),
    ]


def of_optimum(sweep: Sweep, full: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per tie rule and cell whose trials were solved: the cell and :class:`stats.OfOptimum`'s figures."""
    out = []
    for ties in sweep.ties:
        for (panel, value, policy, graph), cell_rows in stats.by_cell(rows.under_rule(full, ties)).items():
            s = stats.of_optimum(cell_rows)
            if s is not None:
                out.append({"sweep": sweep.name, "ties": ties, "panel": panel, "value": value, "policy": policy,
                            "graph": graph} | asdict(s))
    return out


def _of_optimum_table(entries: list[dict[str, Any]]) -> list[str]:
    return _table([{
        "ties": e["ties"], "panel": e["panel"], "value": e["value"], "policy": registry.label(e["policy"]),
        "graph": e["graph"], "trials": str(e["trials"]),
        "delivered / optimum": (f"{e['fraction_mean']:.3f} [{e['fraction_ci95_low']:.3f}, "
                                f"{e['fraction_ci95_high']:.3f}]"),
        "delivered / bound": (f"{e['fraction_of_bound_mean']:.3f} [{e['fraction_of_bound_ci95_low']:.3f}, "
                              f"{e['fraction_of_bound_ci95_high']:.3f}]"),
        "delivered": f"{e['delivered_mean']:.1f}",
        "optimum (bound)": f"{e['optimum_mean']:.1f} ({e['bound_mean']:.1f})",
        "proven": f"{e['proven_fraction']:.0%}", "solve time": f"{e['solve_time_mean_s']:.2f} s",
    } for e in entries])


def _poa_table(sweep: Sweep, table: list[dict[str, Any]]) -> list[str]:
    """Per graph and policy: W / W* over every recorded step of every trial, beside the bound."""
    entries = []
    for (_, _value, policy, graph), cell_rows in stats.by_cell(table).items():
        measured = [r for r in cell_rows if r["poa_steps"] > 0]
        if not measured:
            continue
        steps = sum(r["poa_steps"] for r in measured)
        gamma = measured[0]["gamma"]
        entries.append({"graph": graph, "gamma": str(gamma), "bound 1/(1+gamma)": f"{poa_bound(gamma):.3f}",
                        "policy": registry.label(policy), "steps": str(steps),
                        "mean": f"{sum(r['poa_mean'] * r['poa_steps'] for r in measured) / steps:.4f}",
                        "5th percentile (trials' mean)": f"{sum(r['poa_p5'] for r in measured) / len(measured):.4f}",
                        "minimum": f"{min(r['poa_min'] for r in measured):.4f}"})
    return _table(entries)


class Written(NamedTuple):
    path: Path
    claims: list[claims.Claim]
    of_optimum: list[dict[str, Any]]  # of_optimum's entries of every sweep run with clairvoyant = true


def write_report(folder: Path) -> Written:
    """Write ``folder/report.md`` from every sweep whose results lie in ``folder`` or a subfolder."""
    found = find_runs(folder)
    if not found:
        raise SweepError(f"no sweep results in {folder} (run 'mrta sweep fig3 --out {folder}' first)")
    judged: list[claims.Claim] = []
    sections: list[str] = []
    ranks: list[dict[str, str]] = []
    optimum: list[dict[str, Any]] = []
    for sweep, meta, where in found:
        full = rows.read_csv(where / meta["csv"])
        judged += claims.judge(sweep, full)
        ranks += claims.ranks_by_rule(sweep, full)
        table = rows.under_rule(full, sweep.ties[0])
        figure = os.path.relpath(where / meta["figures"][0], folder)
        rules = (f" Figure and tables below: tie rule `{sweep.ties[0]}`; the claims are judged under each of "
                 f"{', '.join(f'`{t}`' for t in sweep.ties)}." if len(sweep.ties) > 1
                 else f" Tie rule `{sweep.ties[0]}`.")
        sections += [f"## {sweep.name}: {sweep.title}", "", _run_line(meta) + rules, "",
                     f"![{sweep.name}]({figure})", ""]
        entries = of_optimum(sweep, full)
        optimum += entries
        if entries:
            sections += [
                "### Packages delivered as a fraction of the clairvoyant optimum (per trial, mean [95% CI])", "",
                "The optimum of each trial's world (world/clairvoyant.py, CP-SAT, "
                f"{sweep.clairvoyant_time_limit_s:g} s "
                "per trial): the most packages a fleet knowing every package and every flight time in advance could "
                "deliver, on the same seeds as the policies, so each trial's ratio is paired. 'optimum': the best plan "
                "found; 'bound': its proven upper bound, equal on the proven trials; delivered / bound is at most 1 "
                "by construction, delivered / optimum only on proven trials.", "",
                *_of_optimum_table(entries)]
        if sweep.figure == "ablation":
            sections += _ablation_sections(sweep, full)
        if sweep.figure == "poa-vs-gamma":
            sections += ["### W / W* per planning step (world/optimum.py) against the valid-utility-game bound", "",
                         *_poa_table(sweep, table)]
        if sweep.figure == "ratio-to-first":
            sections += ["### Efficiency ratio against each panel's first point (same seeds)", ""]
            sections += _table(claims.against_first(sweep, table))
            continue
        if sweep.figure == "efficiency-ratio":
            sections += [f"### Efficiency ratio and packages delivered against `{sweep.reference_graph}` "
                         "(same seeds)", ""] + _table(claims.welfare_against_reference(sweep, table))
            continue
        sections += ["### Fraction late (mean +/- 95% CI, sd) and time per planning step", ""]
        sections += _table(claims.cell_means(sweep, table))
        sections += ["### Paired differences of the fraction late, IBR minus each policy (mean [95% CI])", ""]
        sections += _table(claims.paired_against_ibr(sweep, table))
        if sweep.figure == "late-boxes":
            entries = claims.paired_against_first_graph(sweep, table)
            for panel in sweep.panels:
                sections += [f"### {panel.title}: fraction late minus under the first graph"
                             f", paired (mean [95% CI])", ""]
                sections += _table([e for e in entries if e["panel"] == panel.title])
    counts = {h: sum(c.holds == h for c in judged) for h in ("yes", "partly", "no")}
    claim_rows = [{"#": str(i), "sweep": c.figure, "ties": c.ties, "claim (the paper's words)": c.claim,
                   "how judged": c.rule, "measured": c.measured, "holds": c.holds} for i, c in enumerate(judged, 1)]
    tie_rules = list(dict.fromkeys(c.ties for c in judged))
    verdicts: dict[tuple[str, str], dict[str, str]] = {}
    for c in judged:
        verdicts.setdefault((c.figure, c.claim), {"sweep": c.figure, "claim": c.claim})[c.ties] = c.holds
    by_rule = [v | {"changes with the rule": "yes" if len({v.get(r) for r in tie_rules}) > 1 else ""}
               for v in verdicts.values()]
    per_rule = ", ".join(f"`{r}` {sum(c.holds == 'yes' for c in judged if c.ties == r)} of "
                         f"{sum(c.ties == r for c in judged)}" for r in tie_rules)
    text = "\n".join([
        "# The paper's claims, measured", "",
        f"{len(judged)} claims: {counts['yes']} hold, {counts['partly']} partly, {counts['no']} do not. "
        "Every claim is judged by the stated rule over the configurations it covers: yes when the rule is met "
        "in all of them (in most, for a claim about most), partly when in some, no when in none. "
        + claims.TOLERANCES, "",
        "Paired comparisons use common random numbers: trial i of every cell runs on the same seed, so policies "
        "and graphs compared on it face the same packages and the same would-be flight times; an interval is the "
        "mean of the per-trial differences +/- the 97.5 % quantile of Student's t (n - 1 degrees of freedom) times "
        "its standard error. The paper gives no such intervals. The "
        "efficiency ratio is the number of packages delivered in time, summed over the trials, under the graph "
        "over the same sum under full communication (95% interval: the ratio estimator's, delta method).", "",
        "## The tie rule", "",
        "The success probability p = F(deadline - t) is exactly 1 once the slack exceeds the travel time's support, "
        "so which of several equally valued packages a drone takes is decided by the tie rule, which the paper does "
        "not state (`ties`: `index` lowest package number, `deadline` earliest deadline, `random` a seeded order; "
        f"agents/ties.py). Claims that hold, per rule: {per_rule}.", "",
        "### Verdicts by tie rule", "", *_table(by_rule),
        "### Rank of each policy by tie rule (mean fraction late)", "", *_table(ranks),
        "## Claims", "", *_table(claim_rows), *sections,
    ])
    path = folder / REPORT
    tmp = path.with_name(REPORT + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)
    return Written(path, judged, optimum)
