"""Statistics over a sweep's rows: per cell, paired on common random numbers, the efficiency ratio."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from world.summary import mean_sem, paired_difference, t95

Row = dict[str, Any]
CellId = tuple[str, str, str, str]  # panel, value, policy, graph


def by_cell(table: list[Row]) -> dict[CellId, list[Row]]:
    """Each cell's rows in trial order; cells in the table's order."""
    out: dict[CellId, list[Row]] = {}
    for r in table:
        out.setdefault((r["panel"], r["value"], r["policy"], r["graph"]), []).append(r)
    return {k: sorted(v, key=lambda r: r["trial"]) for k, v in out.items()}


@dataclass(frozen=True)
class CellStats:
    trials: int
    frac_late_mean: float
    frac_late_sem: float
    frac_late_std: float
    step_time_mean_s: float  # over every planning step of every trial

    @property
    def ci95(self) -> float:
        return t95(self.trials) * self.frac_late_sem if self.frac_late_sem > 0 else 0.0


def cell_stats(cell_rows: list[Row]) -> CellStats:
    frac = [r["frac_late"] for r in cell_rows]
    mean, sem = mean_sem(frac)
    steps = sum(r["planning_steps"] for r in cell_rows)
    total = sum(r["step_time_total_s"] for r in cell_rows)
    return CellStats(len(frac), mean, sem, float(np.std(frac, ddof=1)) if len(frac) > 1 else 0.0,
                     total / steps if steps else math.nan)


def paired(a: list[Row], b: list[Row], column: str = "frac_late") -> dict[str, float]:
    """Mean of a - b over the trials both cells ran on the same seeds, with its 95 % interval."""
    if [r["trial"] for r in a] != [r["trial"] for r in b] or {r["seed"] for r in a} != {r["seed"] for r in b}:
        raise ValueError("paired cells must have run the same trials on the same seed")
    return paired_difference([r[column] for r in a], [r[column] for r in b])


@dataclass(frozen=True)
class Ratio:
    value: float
    ci95_low: float
    ci95_high: float
    trials: int


def efficiency_ratio(welfare: list[float], reference: list[float]) -> Ratio:
    """Welfare summed over the trials under a graph, over the same sum under full communication on
    the same seeds; the 95 % interval is the ratio estimator's (delta method, paired residuals
    a_i - R b_i; t quantile). Equal welfare trial by trial gives exactly 1 with a zero-width interval."""
    a, b = np.asarray(welfare, float), np.asarray(reference, float)
    if a.shape != b.shape or a.size == 0:
        raise ValueError("the efficiency ratio needs the same trials under both graphs")
    ratio = float(a.sum() / b.sum())
    n = a.size
    se = float(math.sqrt(((a - ratio * b) ** 2).sum() / (n - 1) / n) / b.mean()) if n > 1 else 0.0
    half = t95(n) * se if se > 0 else 0.0
    return Ratio(ratio, ratio - half, ratio + half, n)


@dataclass(frozen=True)
class OfOptimum:
    """A cell's deliveries against its trials' clairvoyant optima (same worlds, paired per trial)."""

    trials: int
    delivered_mean: float
    optimum_mean: float  # the best plan's deliveries
    bound_mean: float  # the proven bound (= the optimum on a proven trial)
    proven_fraction: float
    solve_time_mean_s: float
    fraction_mean: float  # mean over trials of delivered / optimum
    fraction_ci95_low: float
    fraction_ci95_high: float
    fraction_of_bound_mean: float  # mean over trials of delivered / bound: at most 1 by construction
    fraction_of_bound_ci95_low: float
    fraction_of_bound_ci95_high: float


def _mean_ci(values: list[float]) -> tuple[float, float, float]:
    mean, sem = mean_sem(values)
    half = t95(len(values)) * sem if sem > 0 else 0.0
    return mean, mean - half, mean + half


def of_optimum(cell_rows: list[Row]) -> OfOptimum | None:
    """Per trial delivered / optimum and delivered / bound, their means and 95 % intervals (t), over the
    trials whose best plan delivers something (nan, not measured, is not > 0); None when there are none."""
    solved = [r for r in cell_rows if r["optimum"] > 0]
    if not solved:
        return None
    fraction = _mean_ci([r["delivered"] / r["optimum"] for r in solved])
    of_bound = _mean_ci([r["delivered"] / r["optimum_bound"] for r in solved])
    return OfOptimum(len(solved), float(np.mean([r["delivered"] for r in solved])),
                     float(np.mean([r["optimum"] for r in solved])),
                     float(np.mean([r["optimum_bound"] for r in solved])),
                     float(np.mean([r["optimum_proven"] is True for r in solved])),
                     float(np.mean([r["optimum_solve_time_s"] for r in solved])), *fraction, *of_bound)
