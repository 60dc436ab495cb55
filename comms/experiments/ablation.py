"""The ablation of the reference behaviours (``figure = "ablation"``): each switch's effect on the
fraction late, alone and as a step of the cumulative series, paired by trial against the paper's
text, and the share of the gap to the paper's code's figure that each step explains.

A sweep of this kind has two panels: ``alone`` (first value: the baseline, the paper's text; then one
switch per value) and ``cumulative`` (switches added one after another; the last has every one on).
"""

from __future__ import annotations

from dataclasses import dataclass

from agents import registry
from comms.experiments.stats import Row, by_cell, cell_stats, paired
from comms.experiments.sweep import Sweep
from world.reference import POLICIES
from world.summary import t95


@dataclass(frozen=True)
class Effect:
    policy: str
    label: str  # the switch (alone) or "+ switch" (cumulative)
    mean: float  # fraction late of the variant
    ci95: float  # half-width of its 95 % interval
    effect: dict[str, float]  # paired difference (mean, ci95_low, ci95_high)
    share: float | None  # of the gap to the paper's code (cumulative steps only)


class Ablation:
    def __init__(self, sweep: Sweep, table: list[Row]) -> None:
        self.sweep = sweep
        self._cells = by_cell(table)
        self.graph = sweep.graphs[0]
        self.alone_panel, self.cumulative_panel = sweep.panels
        self.baseline_label = self.alone_panel.points()[0][0]

    def _rows(self, panel: str, value: str, policy: str) -> list[Row]:
        return self._cells[(panel, value, policy, self.graph)]

    def baseline(self, policy: str) -> list[Row]:
        return self._rows(self.alone_panel.name, self.baseline_label, policy)

    def gap(self, policy: str) -> float | None:
        """The paper's code's first figure minus the paper's text's mean fraction late."""
        target = self.sweep.paper_code_late.get(policy)
        return None if not target else target[0] - cell_stats(self.baseline(policy)).frac_late_mean

    def _effect(self, policy: str, label: str, rows: list[Row], against: list[Row], share: bool) -> Effect:
        s = cell_stats(rows)
        d = paired(rows, against)
        gap = self.gap(policy) if share else None
        return Effect(policy, label, s.frac_late_mean, s.ci95, d, d["mean"] / gap if gap else None)

    def alone(self, policy: str) -> list[Effect]:
        base = self.baseline(policy)
        return [self._effect(policy, label, self._rows(self.alone_panel.name, label, policy), base, False)
                for label, _ in self.alone_panel.points()[1:]]

    def cumulative(self, policy: str) -> list[Effect]:
        out, previous = [], self.baseline(policy)
        for label, _ in self.cumulative_panel.points():
            rows = self._rows(self.cumulative_panel.name, label, policy)
            out.append(self._effect(policy, label, rows, previous, True))
            previous = rows
        return out

    def all_on(self, policy: str) -> Effect:
        """Every switch on, against the paper's text (the share: of the whole gap)."""
        label = self.cumulative_panel.points()[-1][0]
        return self._effect(policy, label, self._rows(self.cumulative_panel.name, label, policy),
                            self.baseline(policy), True)


def _ci(d: dict[str, float]) -> str:
    return f"{d['mean']:+.3f} [{d['ci95_low']:+.3f}, {d['ci95_high']:+.3f}]"


def _reads(policy: str, label: str) -> bool:
    """Whether the policy reads the switch a value is named after."""
    switch = label.removeprefix("+ ")
    return switch not in POLICIES or policy in POLICIES[switch]


def alone_table(ablation: Ablation) -> list[dict[str, str]]:
    """Per switch, each policy's change in the fraction late with it alone on (paired, 95 % CI)."""
    sweep = ablation.sweep
    by_policy = {p: ablation.alone(p) for p in sweep.policies}
    out = []
    for i, (label, _) in enumerate(ablation.alone_panel.points()[1:]):
        entry = {"switch": f"`{label}`"}
        for p in sweep.policies:
            e = by_policy[p][i]
            entry[registry.label(p)] = _ci(e.effect) if _reads(p, label) else "(not read)"
        out.append(entry)
    return out


def cumulative_table(ablation: Ablation) -> list[dict[str, str]]:
    """Per step, each policy's fraction late, the step's paired effect and its share of the gap."""
    sweep = ablation.sweep
    base = {p: cell_stats(ablation.baseline(p)) for p in sweep.policies}
    out = [{"step": ablation.baseline_label} | {
        registry.label(p): f"{base[p].frac_late_mean:.3f} +/- {base[p].ci95:.3f}" for p in sweep.policies}]
    by_policy = {p: ablation.cumulative(p) for p in sweep.policies}
    for i, (label, _) in enumerate(ablation.cumulative_panel.points()):
        entry = {"step": f"`{label}`"}
        for p in sweep.policies:
            e = by_policy[p][i]
            if not _reads(p, label):
                entry[registry.label(p)] = f"{e.mean:.3f} (not read)"
                continue
            share = "" if e.share is None else f", {100 * e.share:.0f} % of the gap"
            entry[registry.label(p)] = f"{e.mean:.3f}; step {_ci(e.effect)}{share}"
        out.append(entry)
    return out


def all_on_table(by_rule: dict[str, Ablation]) -> list[dict[str, str]]:
    """Every switch on against the paper's code's figures, under each tie rule the sweep ran: within the
    95 % interval, and what remains."""
    out = []
    for rule, ablation in by_rule.items():
        for p in ablation.sweep.policies:
            e = ablation.all_on(p)
            n = len(ablation.baseline(p))
            base = cell_stats(ablation.baseline(p))
            target = ablation.sweep.paper_code_late.get(p, [])
            inside = [f for f in target if abs(f - e.mean) <= e.ci95]
            out.append({
                "policy": registry.label(p),
                "ties": rule,
                "paper's text": f"{base.frac_late_mean:.3f} +/- {base.ci95:.3f}",
                "every switch on (mean +/- 95% CI)": f"{e.mean:.3f} +/- {e.ci95:.3f} ({n} trials, t {t95(n):.2f})",
                "paper's code": " / ".join(f"{f:.3f}" for f in target) or "-",
                "within the CI": ("yes: " + ", ".join(f"{f:.3f}" for f in inside)) if inside else "no",
                "remaining gap (code - all on)": " / ".join(f"{f - e.mean:+.3f}" for f in target) or "-",
                "share of the gap explained": "-" if e.share is None else f"{100 * e.share:.0f} %",
            })
    return out


def best_step_table(by_rule: dict[str, Ablation]) -> list[dict[str, str]]:
    """Per policy and tie rule, the cumulative step closest to the paper's code's first figure."""
    out = []
    for rule, ablation in by_rule.items():
        for p in ablation.sweep.policies:
            target = ablation.sweep.paper_code_late.get(p)
            if not target:
                continue
            steps = [e for e in ablation.cumulative(p) if _reads(p, e.label)]
            best = min(steps, key=lambda e: abs(e.mean - target[0]))
            out.append({"policy": registry.label(p), "ties": rule, "closest step": f"`{best.label}`",
                        "fraction late": f"{best.mean:.3f} +/- {best.ci95:.3f}", "paper's code": f"{target[0]:.3f}",
                        "within the CI": "yes" if abs(best.mean - target[0]) <= best.ci95 else "no"})
    return out
