"""The paper's claims about its three result figures, judged against a sweep's rows, and the paired
comparisons on common random numbers behind them.

Every claim is quoted in the paper's words with the rule that judges it over the configurations it
covers: it holds ("yes") when the rule is met in all of them (in most of them, for a claim about
"most"), "partly" when in some, "no" when in none. A claim whose panel or policy the sweep lacks is
left out. The words the paper leaves vague get one stated reading each (:data:`TOLERANCES`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Literal

from agents import registry
from comms.experiments import rows
from comms.experiments.stats import CellId, CellStats, Ratio, Row, by_cell, cell_stats, efficiency_ratio, paired
from comms.experiments.sweep import Panel, Sweep

Holds = Literal["yes", "partly", "no"]
CLOSE = 0.02  # "competitive", "comparable performance", "approaches": fraction late within 0.02
TWO_ORDERS = 10 ** 1.5  # a ratio that rounds to 100 on a log scale
SAME_ORDER = 10.0  # "comparable computation time": at most ten times slower
TOLERANCES = (
    f"'competitive', 'comparable performances' and 'approaches' mean a mean fraction late within {CLOSE} of "
    f"the other; 'two orders of magnitude' a ratio of at least 10^1.5 = {TWO_ORDERS:.1f}; 'comparable "
    f"computation time' at most {SAME_ORDER:g} times slower; 'approximately 0.86-0.90' within [0.85, 0.91]; "
    "the time per planning step is the mean over all planning steps of all trials."
)


@dataclass(frozen=True)
class Claim:
    figure: str
    claim: str  # the paper's words
    rule: str
    measured: str
    holds: Holds
    ties: str = "index"  # the tie rule the sweep's cells ran under


def _judge(met: int, cases: int, most: bool = False) -> Holds:
    if met == cases or (most and met > cases / 2):
        return "yes"
    return "partly" if met else "no"


def _name(policy: str) -> str:
    return registry.label(policy)


def _late(x: float) -> str:
    return f"{x:.3f}"


def _time(seconds: float) -> str:
    return f"{seconds * 1e3:.2f} ms" if seconds >= 1e-3 else f"{seconds * 1e6:.0f} us"


def _ci(d: dict[str, float], fmt: str = "+.3f") -> str:
    return f"{d['mean']:{fmt}} [{d['ci95_low']:{fmt}}, {d['ci95_high']:{fmt}}]"


class SweepView:
    """A sweep's rows by cell, with each panel's points (value, graph) in the sweep's order."""

    def __init__(self, sweep: Sweep, table: list[Row]) -> None:
        self.sweep = sweep
        self.cells = by_cell(table)
        self._stats: dict[CellId, CellStats] = {}
        self.panels = {p.name: p for p in sweep.panels}

    def points(self, panel: Panel) -> list[tuple[str, str]]:
        return self.sweep.points(panel)

    def stats(self, panel: str, value: str, policy: str, graph: str) -> CellStats:
        key = (panel, value, policy, graph)
        if key not in self._stats:
            self._stats[key] = cell_stats(self.cells[key])
        return self._stats[key]

    def ranking(self, panel: str, value: str, graph: str) -> list[tuple[str, CellStats]]:
        """The policies from the lowest mean fraction late up."""
        return sorted(((p, self.stats(panel, value, p, graph)) for p in self.sweep.policies),
                      key=lambda item: item[1].frac_late_mean)

    def configurations(self) -> list[tuple[str, str, str]]:
        """Every (panel, value, graph) once per distinct configuration (panels share some)."""
        seen, out = set(), []
        for panel in self.sweep.panels:
            for value, graph in self.points(panel):
                config = rows.configuration(self.cells[(panel.name, value, self.sweep.policies[0], graph)][0])
                if config not in seen:
                    seen.add(config)
                    out.append((panel.name, value, graph))
        return out

    def difference(self, panel: str, value: str, graph: str, a: str, b: str) -> str:
        """Policy a's fraction late minus policy b's, paired by trial, with its 95 % interval."""
        return _ci(paired(self.cells[(panel, value, a, graph)], self.cells[(panel, value, b, graph)]))

    def has(self, *policies: str) -> bool:
        return all(p in self.sweep.policies for p in policies)


def _per_point(points: list[tuple[str, str, str]], test: Callable[[str, str, str], tuple[bool, str]],
               most: bool = False) -> tuple[str, Holds]:
    results = [test(*point) for point in points]
    met = sum(ok for ok, _ in results)
    several_panels = len({panel for panel, _, _ in points}) > 1
    labels = [f"{panel} {value}" if several_panels else value for panel, value, _ in points]
    measured = "; ".join(f"{label}: {text}" for label, (_, text) in zip(labels, results)) + f" ({met} of {len(points)})"
    return measured, _judge(met, len(points), most)


def _ibr_lowest(view: SweepView) -> Callable[[str, str, str], tuple[bool, str]]:
    def test(panel: str, value: str, graph: str) -> tuple[bool, str]:
        ranking = view.ranking(panel, value, graph)
        best, best_stats = ranking[0]
        ibr = view.stats(panel, value, "ibr", graph)
        if best == "ibr":
            runner_up, other = ranking[1]
            return True, (f"IBR {_late(ibr.frac_late_mean)} lowest, "
                          f"next {_name(runner_up)} {_late(other.frac_late_mean)} "
                          f"(IBR - {_name(runner_up)} {view.difference(panel, value, graph, 'ibr', runner_up)})")
        return False, (f"{_name(best)} {_late(best_stats.frac_late_mean)} < IBR {_late(ibr.frac_late_mean)} "
                       f"(IBR - {_name(best)} {view.difference(panel, value, graph, 'ibr', best)})")
    return test


def _ibr_close_to_best(view: SweepView) -> Callable[[str, str, str], tuple[bool, str]]:
    def test(panel: str, value: str, graph: str) -> tuple[bool, str]:
        best, best_stats = view.ranking(panel, value, graph)[0]
        gap = view.stats(panel, value, "ibr", graph).frac_late_mean - best_stats.frac_late_mean
        if best == "ibr":
            return True, f"IBR {_late(best_stats.frac_late_mean)} is the best"
        return gap <= CLOSE, (f"IBR {gap:+.3f} from the best, {_name(best)} "
                              f"(paired {view.difference(panel, value, graph, 'ibr', best)})")
    return test


def _trend(view: SweepView, panel: Panel, rising: bool) -> tuple[str, Holds]:
    points = view.points(panel)
    texts, met = [], 0
    for policy in view.sweep.policies:
        means = [view.stats(panel.name, v, policy, g).frac_late_mean for v, g in points]
        ok = all((b > a) if rising else (b < a) for a, b in zip(means, means[1:]))
        met += ok
        (v0, g0), (v1, g1) = points[0], points[-1]
        change = _ci(paired(view.cells[(panel.name, v1, policy, g1)], view.cells[(panel.name, v0, policy, g0)]))
        texts.append(f"{_name(policy)} " + " -> ".join(map(_late, means)) + f" (last - first {change})")
    return "; ".join(texts) + f" ({met} of {len(view.sweep.policies)} policies)", _judge(met, len(view.sweep.policies))


def _step_ratio(view: SweepView, panel: str, value: str, graph: str, slow: str, fast: str) -> float:
    return (view.stats(panel, value, slow, graph).step_time_mean_s
            / view.stats(panel, value, fast, graph).step_time_mean_s)


def figure3_claims(view: SweepView) -> list[Claim]:
    name, out = view.sweep.name, []
    panel = view.panels.get

    if p := panel("p_new"):
        out.append(Claim(name, "As p_new increases, the task load grows relative to fleet capacity, and all "
                         "algorithms exhibit higher late-delivery rates.",
                         "every policy's mean fraction late rises with p_new", *_trend(view, p, rising=True)))
        pts = [(p.name, v, g) for v, g in view.points(p)]
        out.append(Claim(name, "IBR remains competitive across all settings [of p_new]",
                         f"IBR within {CLOSE} of the best policy at every p_new",
                         *_per_point(pts, _ibr_close_to_best(view))))
        if view.has("edd", "scoba"):
            def edd_scoba(panel_: str, value: str, graph: str) -> tuple[bool, str]:
                edd, scoba = (view.stats(panel_, value, q, graph).frac_late_mean for q in ("edd", "scoba"))
                return abs(edd - scoba) <= CLOSE, (
                    f"EDD {_late(edd)}, SCoBA {_late(scoba)} "
                    f"(EDD - SCoBA {view.difference(panel_, value, graph, 'edd', 'scoba')})")
            out.append(Claim(name, "EDD and SCoBA have comparable performances",
                             f"|EDD - SCoBA| <= {CLOSE} at every p_new",
                             *_per_point(pts, edd_scoba)))
    if w := panel("window"):
        out.append(Claim(name, "Longer windows give drones more flexibility to reach distant packages, improving "
                         "performance across all methods.", "every policy's mean fraction late falls as w grows",
                         *_trend(view, w, rising=False)))
        if view.has("scoba"):
            pts = [(w.name, v, g) for v, g in view.points(w)]
            lowest = _ibr_lowest(view)

            def best_but_last(panel_: str, value: str, graph: str) -> tuple[bool, str]:
                if (value, graph) != view.points(w)[-1]:
                    return lowest(panel_, value, graph)
                gap = (view.stats(panel_, value, "ibr", graph).frac_late_mean
                       - view.stats(panel_, value, "scoba", graph).frac_late_mean)
                return abs(gap) <= CLOSE, f"IBR - SCoBA {view.difference(panel_, value, graph, 'ibr', 'scoba')}"
            out.append(Claim(name, "IBR maintains the best performance across all window durations except for w = 45 "
                             "min, where its performance approaches that of SCoBA.",
                             f"IBR lowest at every w but the longest; there within {CLOSE} of SCoBA",
                             *_per_point(pts, best_but_last)))
    if f := panel("fleet"):
        pts = [(f.name, v, g) for v, g in view.points(f)]
        if view.has("scoba"):
            def ibr_or_scoba(panel_: str, value: str, graph: str) -> tuple[bool, str]:
                best, stats = view.ranking(panel_, value, graph)[0]
                return best in ("ibr", "scoba"), f"{_name(best)} {_late(stats.frac_late_mean)}"
            out.append(Claim(name, "IBR and SCoBA achieve the best performance in most configurations",
                             "IBR or SCoBA has the lowest mean fraction late in most fleet configurations",
                             *_per_point(pts, ibr_or_scoba, most=True)))

            def two_orders(panel_: str, value: str, graph: str) -> tuple[bool, str]:
                ratio = _step_ratio(view, panel_, value, graph, "scoba", "ibr")
                return ratio >= TWO_ORDERS, f"SCoBA/IBR {ratio:.1f}x"
            out.append(Claim(name, "IBR's computation time is two orders of magnitude smaller than that of SCoBA.",
                             f"SCoBA's time per planning step >= {TWO_ORDERS:.1f} x IBR's in every fleet configuration",
                             *_per_point(pts, two_orders)))
    if c := panel("conflict"):
        pts = [(c.name, v, g) for v, g in view.points(c)]
        out.append(Claim(name, "IBR continues to outperform the baselines across all conflict levels.",
                         "IBR has the lowest mean fraction late at every conflict level",
                         *_per_point(pts, _ibr_lowest(view))))
        if view.has("scoba"):
            times = [(v, view.stats(c.name, v, "scoba", g).step_time_mean_s) for v, g in view.points(c)]
            highest = max(times, key=lambda t: t[1])[0]
            out.append(Claim(name, "SCoBA also exhibits higher computation time at the High conflict level",
                             "SCoBA's time per planning step is highest at the last (High) level",
                             ", ".join(f"{v} {_time(t)}" for v, t in times),
                             "yes" if highest == times[-1][0] else "no"))
    configs = view.configurations()
    out.append(Claim(name, "Our results show that IBR achieves superior performance while maintaining high "
                     "computational efficiency.", "IBR has the lowest mean fraction late in most configurations",
                     *_per_point(configs, _ibr_lowest(view), most=True)))
    out.append(Claim(name, "[IBR yields] consistently better task-completion performance",
                     "IBR has the lowest mean fraction late in every configuration",
                     *_per_point(configs, _ibr_lowest(view))))
    if view.has("edd", "hungarian"):
        def comparable(panel_: str, value: str, graph: str) -> tuple[bool, str]:
            ratio = max(_step_ratio(view, panel_, value, graph, "ibr", q) for q in ("edd", "hungarian"))
            return ratio <= SAME_ORDER, f"{ratio:.1f}x"
        out.append(Claim(name, "under full communication, "
                               "IBR achieves computation times comparable to EDD and Hungarian",
                         f"IBR's time per planning step at most {SAME_ORDER:g} x EDD's and Hungarian's in every "
                         "configuration (shown: the larger of IBR/EDD and IBR/Hungarian)",
                         *_per_point(configs, comparable)))
    return out


def figure4_claims(view: SweepView) -> list[Claim]:
    name, out = view.sweep.name, []
    pts = [(p.name, v, g) for p in view.sweep.panels for v, g in view.points(p)]
    out.append(Claim(name, "IBR maintains a lower fraction of delayed tasks ... across all communication topologies",
                     "IBR has the lowest mean fraction late under every graph", *_per_point(pts, _ibr_lowest(view))))

    def least_spread(panel: str, value: str, graph: str) -> tuple[bool, str]:
        spread = {p: view.stats(panel, value, p, graph).frac_late_std for p in view.sweep.policies}
        lowest, other = sorted(spread, key=spread.__getitem__)[:2]
        if lowest == "ibr":
            return True, f"IBR sd {spread['ibr']:.3f} lowest, next {_name(other)} {spread[other]:.3f}"
        return False, f"{_name(lowest)} sd {spread[lowest]:.3f} < IBR {spread['ibr']:.3f}"
    out.append(Claim(name, "[IBR] exhibits less variance across all communication topologies",
                     "IBR's standard deviation of the fraction late is the lowest under every graph",
                     *_per_point(pts, least_spread)))
    if d := view.panels.get("directed"):
        out.append(Claim(name, "As gamma(G) increases, performance degrades for all methods",
                         "every policy's mean fraction late rises with gamma", *_trend(view, d, rising=True)))
    if u := view.panels.get("undirected"):
        upts = [(u.name, v, g) for v, g in view.points(u)]
        out.append(Claim(name, "for different undirected graph topologies, IBR's performance also remains competitive",
                         f"IBR within {CLOSE} of the best policy under every undirected graph",
                         *_per_point(upts, _ibr_close_to_best(view))))
    return out


def ratios(view: SweepView) -> dict[tuple[str, str, str], list[tuple[int, str, Ratio]]]:
    """Per (panel, value, policy): (gamma, graph, Ratio) for each graph of the panel."""
    out = {}
    for panel in view.sweep.panels:
        for value, setting in panel.points():
            for policy in view.sweep.policies:
                reference = [r["delivered"]
                             for r in view.cells[(panel.name, value, policy, view.sweep.full_communication)]]
                out[(panel.name, value, policy)] = [
                    (view.cells[(panel.name, value, policy, g)][0]["gamma"], g,
                     efficiency_ratio([r["delivered"] for r in view.cells[(panel.name, value, policy, g)]], reference))
                    for g in view.sweep.graphs_of(panel, setting)]
    return out


def figure5_claims(view: SweepView) -> list[Claim]:
    name, out = view.sweep.name, []
    series = ratios(view)
    at = {key: {gamma: r for gamma, _, r in points} for key, points in series.items()}
    below5 = [(key, gamma, r) for key, by_gamma in at.items() for gamma, r in by_gamma.items() if gamma <= 4]
    if below5:
        met = sum(r.value > 0.98 for _, _, r in below5)
        low = min(below5, key=lambda item: item[2].value)
        out.append(Claim(name, "the efficiency ratio remains above 0.98 for gamma(G) <= 4"
                               " across different parameter sweeps",
                         "every ratio at gamma <= 4 exceeds 0.98",
                         f"lowest {low[2].value:.3f} ({low[0][1]}, gamma {low[1]}); {met} of {len(below5)} above 0.98",
                         _judge(met, len(below5))))
    with5 = {key: by_gamma for key, by_gamma in at.items() if 5 in by_gamma}
    if with5:
        def drop_text(key: tuple[str, str, str], by_gamma: dict) -> tuple[bool, str]:
            drops = {g: by_gamma[g - 1].value - by_gamma[g].value for g in sorted(by_gamma) if g - 1 in by_gamma}
            last = drops.pop(5)
            return all(last > d for d in drops.values()), (
                f"{key[1]}: 4->5 {last:.3f}, largest before {max(drops.values(), default=math.nan):.3f}")
        results = [drop_text(k, v) for k, v in with5.items()]
        met = sum(ok for ok, _ in results)
        out.append(Claim(name, "A sharper drop occurs when moving from gamma(G) = 4 to gamma(G) = 5"
                               " (complete isolation)",
                         "in every scenario the ratio's drop from gamma 4 to 5 exceeds every earlier drop",
                         "; ".join(t for _, t in results) + f" ({met} of {len(results)})", _judge(met, len(results))))
        at5 = {key: by_gamma[5] for key, by_gamma in with5.items()}
        met = sum(0.85 <= r.value <= 0.91 for r in at5.values())
        out.append(Claim(name, "the ratio falls to approximately 0.86-0.90 depending on the scenario [at gamma(G) = 5]",
                         "every ratio at gamma 5 lies in [0.85, 0.91]",
                         "; ".join(f"{k[1]} {r.value:.3f} [{r.ci95_low:.3f}, {r.ci95_high:.3f}]"
                                   for k, r in at5.items())
                         + f" ({met} of {len(at5)})", _judge(met, len(at5))))
        first = next(iter(at5))
        lowest = min(at5, key=lambda k: at5[k].value)
        out.append(Claim(name, "The nominal configuration (5 depots/15 drones) degrades the most",
                         "the first scenario (nominal) has the lowest ratio at gamma 5",
                         f"nominal {at5[first].value:.3f}; lowest {lowest[1]} {at5[lowest].value:.3f}",
                         "yes" if lowest == first else "no"))
    return out


def judge(sweep: Sweep, table: list[Row]) -> list[Claim]:
    """Every claim of the sweep's figure, under each tie rule the sweep ran (rule by rule)."""
    kind: Callable[[SweepView], list[Claim]] = {"late-and-time": figure3_claims, "late-boxes": figure4_claims,
            "efficiency-ratio": figure5_claims}.get(sweep.figure, lambda _: [])  # poa-vs-gamma: no paper claim
    return [replace(c, ties=ties) for ties in sweep.ties for c in kind(SweepView(sweep, rows.under_rule(table, ties)))]


RANKED_POINTS = (("p_new", "0.5", "default configuration"), ("conflict", "High", "high conflict"),
                 ("fleet", "10/100", "10 depots / 100 drones"))


def ranks_by_rule(sweep: Sweep, table: list[Row]) -> list[dict[str, str]]:
    """Per tie rule, the policies' rank (lowest mean fraction late first) at the default configuration,
    at high conflict and at 10 depots / 100 drones (the points of Fig. 3 that the sweep has)."""
    out = []
    for panel, value, label in RANKED_POINTS:
        if panel not in {p.name for p in sweep.panels}:
            continue
        for ties in sweep.ties:
            view = SweepView(sweep, rows.under_rule(table, ties))
            if (panel, value, sweep.policies[0], "complete") not in view.cells:
                continue
            ranking = view.ranking(panel, value, "complete")
            entry = {"configuration": label, "ties": ties}
            entry |= {f"rank {i}": f"{_name(p)} {_late(s.frac_late_mean)}" for i, (p, s) in enumerate(ranking, 1)}
            out.append(entry)
    return out


def cell_means(sweep: Sweep, table: list[Row]) -> list[dict[str, str]]:
    """Per panel point and policy: the mean fraction late with its 95 % interval (and standard
    deviation), and the mean time per planning step."""
    view = SweepView(sweep, table)
    out = []
    for panel in sweep.panels:
        for value, graph in view.points(panel):
            entry = {"panel": panel.title, "value": value}
            for policy in sweep.policies:
                s = view.stats(panel.name, value, policy, graph)
                entry[_name(policy)] = (f"{_late(s.frac_late_mean)} +/- {s.ci95:.3f} (sd {s.frac_late_std:.3f}), "
                                        f"{_time(s.step_time_mean_s)}")
            out.append(entry)
    return out


def paired_against_ibr(sweep: Sweep, table: list[Row]) -> list[dict[str, str]]:
    """Per panel point: IBR's fraction late minus each other policy's, paired by trial (95 % CI)."""
    view = SweepView(sweep, table)
    out = []
    for panel in sweep.panels:
        for value, graph in view.points(panel):
            entry = {"panel": panel.title, "value": value}
            for policy in sweep.policies:
                if policy != "ibr":
                    entry[f"IBR - {_name(policy)}"] = _ci(paired(view.cells[(panel.name, value, "ibr", graph)],
                                                                 view.cells[(panel.name, value, policy, graph)]))
            out.append(entry)
    return out


def paired_against_first_graph(sweep: Sweep, table: list[Row]) -> list[dict[str, str]]:
    """Per graph panel and policy: each graph's fraction late minus the panel's first graph's, paired."""
    view = SweepView(sweep, table)
    out = []
    for panel in sweep.panels:
        points = view.points(panel)
        (v0, g0), rest = points[0], points[1:]
        for policy in sweep.policies:
            entry = {"panel": panel.title, "policy": _name(policy)}
            for value, graph in rest:
                entry[f"{value} - {v0}"] = _ci(paired(view.cells[(panel.name, value, policy, graph)],
                                                      view.cells[(panel.name, v0, policy, g0)]))
            out.append(entry)
    return out


def ratios_to_first(view: SweepView) -> dict[tuple[str, str], list[tuple[str, str, Ratio]]]:
    """Per (panel, policy): (value, graph, Ratio) of each point's packages delivered in time over the
    panel's first point's, on the same seeds (the first point's ratio is 1)."""
    out = {}
    for panel in view.sweep.panels:
        points = view.points(panel)
        for policy in view.sweep.policies:
            first = [r["delivered"] for r in view.cells[(panel.name, *points[0][:1], policy, points[0][1])]]
            out[(panel.name, policy)] = [
                (value, graph,
                 efficiency_ratio([r["delivered"] for r in view.cells[(panel.name, value, policy, graph)]], first))
                for value, graph in points]
    return out


def against_first(sweep: Sweep, table: list[Row]) -> list[dict[str, str]]:
    """Per panel point: gamma over time, the fraction late, the efficiency ratio against the panel's first
    point, the packages delivered minus under it (paired), and the share of the last point's loss."""
    view = SweepView(sweep, table)
    out = []
    for (panel, policy), points in ratios_to_first(view).items():
        (v0, g0, _), last = points[0], points[-1][2]
        for value, graph, r in points:
            cell_rows = view.cells[(panel, value, policy, graph)]
            s = view.stats(panel, value, policy, graph)
            d = paired(cell_rows, view.cells[(panel, v0, policy, g0)], "delivered")
            share = (1 - r.value) / (1 - last.value) if last.value != 1 else math.nan
            out.append({"panel": view.panels[panel].title, "policy": _name(policy), "value": value,
                        "gamma over time": f"{cell_rows[0].get('gamma_mean', cell_rows[0]['gamma']):.2f}",
                        "fraction late [95% CI]": f"{_late(s.frac_late_mean)} +/- {s.ci95:.3f}",
                        f"efficiency ratio vs {v0} [95% CI]": f"{r.value:.4f} [{r.ci95_low:.4f}, {r.ci95_high:.4f}]",
                        f"delivered - under {v0}": _ci(d, "+.2f"),
                        f"share of {points[-1][0]}'s loss": f"{share:.2f}"})
    return out


def welfare_against_reference(sweep: Sweep, table: list[Row]) -> list[dict[str, str]]:
    """Per scenario and graph: the efficiency ratio with its 95 % interval, and the packages delivered
    per trial under the graph minus under full communication, paired."""
    view = SweepView(sweep, table)
    out = []
    for (panel, value, policy), points in ratios(view).items():
        reference = view.cells[(panel, value, policy, sweep.full_communication)]
        for gamma, graph, r in points:
            d = paired(view.cells[(panel, value, policy, graph)], reference, "delivered")
            out.append({"scenario": value, "policy": _name(policy), "graph": graph, "gamma": str(gamma),
                        "efficiency ratio [95% CI]": f"{r.value:.4f} [{r.ci95_low:.4f}, {r.ci95_high:.4f}]",
                        f"delivered - under {sweep.reference_graph}": _ci(d, "+.2f")})
    return out
