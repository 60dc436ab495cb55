"""Statistics over trials: the paper's metrics with their standard errors, and paired differences."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from world import graphs
from world.config import SimulationConfig
from world.optimum import poa_bound, poa_summary
from world.results import EpisodeResult


def mean_sem(values) -> tuple[float, float]:
    a = np.asarray(values, dtype=float)
    if a.size == 0:
        return math.nan, math.nan
    sem = float(a.std(ddof=1) / math.sqrt(a.size)) if a.size > 1 else 0.0
    return float(a.mean()), sem


def summarize(results: list[EpisodeResult]) -> dict[str, Any]:
    """The per-batch metrics (keys are the ``--json`` contract of ``mrta simulate``)."""
    frac = [r.frac_late for r in results]
    steps = np.concatenate([np.asarray(r.step_times, float) for r in results]) if results else np.zeros(0)
    rounds = np.concatenate([np.asarray(r.rounds, float) for r in results]) if results else np.zeros(0)
    busy = steps[steps > 0.0]  # a step at which no hub can plan takes no turn and counts 0 (most steps)
    frac_mean, frac_sem = mean_sem(frac)
    gammas = [g for r in results for g in r.gammas]
    return {
        "frac_late_mean": frac_mean,
        "frac_late_sem": frac_sem,
        "tasks_mean": float(np.mean([r.packages for r in results])),
        "delivered_mean": float(np.mean([r.delivered for r in results])),
        "wasted_trips_mean": float(np.mean([r.wasted_trips for r in results])),
        "step_time_mean_s": float(steps.mean()) if steps.size else None,
        "step_time_median_s": float(np.median(steps)) if steps.size else None,
        "step_time_p95_s": float(np.percentile(steps, 95)) if steps.size else None,
        "step_time_busy_median_s": float(np.median(busy)) if busy.size else None,
        "busy_step_share": float(busy.size / steps.size) if steps.size else None,
        "rounds_mean": float(rounds.mean()) if rounds.size else None,
        "rounds_max": int(rounds.max()) if rounds.size else None,
        "rejected_dispatches": int(sum(r.rejected for r in results)),
        # gamma(G(t)) averaged over the ticks (the graph's gamma when it does not change)
        "gamma_mean": float(np.mean(gammas)) if gammas else None,
        # W/W* per planning step (None when not measured: poa = false)
        **poa_summary(r.welfare for r in results if r.welfare is not None),
        "frac_late": frac,
    }


def t95(n: int) -> float:
    """The two-sided 95 % quantile of Student's t with n - 1 degrees of freedom (a mean over n trials);
    1.96 would claim too much for the few trials of a quick run (4.30 for 3 trials)."""
    from scipy import stats  # only comparisons need it, and it takes seconds to import

    return float(stats.t.ppf(0.975, n - 1)) if n > 1 else math.inf


def paired_difference(a: list[float], b: list[float]) -> dict[str, float]:
    """Mean of a - b over common seeds, its standard error and a 95 % confidence interval (t)."""
    d = np.asarray(a, float) - np.asarray(b, float)
    m, s = mean_sem(d)
    half = t95(d.size) * s if s > 0 else 0.0
    return {"mean": m, "sem": s, "ci95_low": m - half, "ci95_high": m + half}


def describe(config: SimulationConfig) -> dict[str, Any]:
    """The configuration's headline, as every command's output starts."""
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
        "ties": config.ties,
        "reference": config.reference.model_dump(),
    } | ({"graph_periods": graph_periods(config)} if config.schedule else {})


def graph_periods(config: SimulationConfig) -> list[dict[str, Any]]:
    """The periods of a graph schedule: ticks [from, to), gamma and the number of edges."""
    return [{"period": p.index, "from": p.start, "to": p.end, "gamma": p.gamma, "edges": p.graph.number_of_edges()}
            for p in config.comm_schedule().periods]


def batch_output(config: SimulationConfig, results: list[EpisodeResult], wall: float, *,
                 iterative: bool) -> dict[str, Any]:
    """What ``mrta simulate``, ``mrta run`` and ``mrta analyze`` print for a batch of trials; the rounds
    per tick only for an iterative policy (one that takes rounds of turns: IBR)."""
    out = describe(config) | summarize(results)
    rounds_mean, rounds_max = out.pop("rounds_mean"), out.pop("rounds_max")
    out["ibr_rounds_mean"] = rounds_mean if iterative else None
    out["ibr_rounds_max"] = rounds_max if iterative else None
    out["poa_bound"] = poa_bound(out["gamma"]) if config.poa else None
    out["wall_time_per_trial_s"] = sum(r.wall_time for r in results) / len(results)
    out["ticks_per_s"] = config.horizon / out["wall_time_per_trial_s"]  # the world's loop (the processes' start not in)
    out["wall_time_s"] = wall
    return out
