"""The tidy table of a sweep: one row per (cell, trial) with every parameter and every result.

A trial's results (:func:`trial_record`) are what the cache keeps; a row adds the cell's identity and
its configuration, flattened (``scoba.max_tasks`` becomes ``scoba_max_tasks``), and, in a sweep with
``clairvoyant = true``, the clairvoyant optimum of the trial's world (:func:`optimum_record`, cached
apart: every cell on the same world and seed shares it, so a policy's deliveries over it are paired
per trial). A column a table was written without reads as not measured (nan; 0 steps).
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from agents.registry import Config
from comms.experiments.sweep import Cell
from world import graphs
from world.config import SimulationConfig
from world.optimum import poa_summary
from world.results import EpisodeResult

if TYPE_CHECKING:  # world.clairvoyant needs OR-Tools (the optimum extra), which reading a table does not
    from world.clairvoyant import Clairvoyant

IDENTITY = ("sweep", "panel", "parameter", "value", "policy", "graph", "undirected", "gamma", "gamma_mean", "cell")
RESULTS = ("packages", "delivered", "late", "frac_late", "wasted_trips", "too_late_arrivals", "dispatches",
           "rejected", "planning_steps", "step_time_total_s", "step_time_mean_s", "step_time_median_s",
           "step_time_max_s", "rounds_mean", "rounds_max", "wall_time_s", "poa_mean", "poa_p5", "poa_min", "poa_steps",
           "timed_on")
# the trial's world solved by world.clairvoyant (nan when the sweep does not ask for it): the best plan's
# deliveries, its proven bound, whether proven optimal within the time limit, and the solve time
CLAIRVOYANT = ("optimum", "optimum_bound", "optimum_proven", "optimum_solve_time_s")
# what depends on the machine that ran the trial (named by timed_on), not on the configuration alone
# (an optimum not proven within its time limit depends on it too)
TIMING = ("step_time_total_s", "step_time_mean_s", "step_time_median_s", "step_time_max_s", "wall_time_s", "timed_on",
          "optimum_solve_time_s")
_INTEGER_RESULTS = {"packages", "delivered", "late", "wasted_trips", "too_late_arrivals", "dispatches", "rejected",
                    "planning_steps", "rounds_max", "poa_steps"}


def _config_columns(config: SimulationConfig) -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for name, value in config.model_dump(mode="json").items():
        if name in ("policy", "graph", "undirected", "schedule"):
            continue
        if isinstance(value, dict):
            flat |= {f"{name}_{k}": v for k, v in value.items()}
        else:
            flat[name] = value
    # the values the episode used, not "default"
    flat["init"] = config.initial_packages
    flat["planner_spread"] = config.planner.value
    flat["welfare"] = config.ibr_welfare
    flat["schedule"] = json.dumps([e.model_dump(mode="json", exclude_defaults=True) for e in config.schedule],
                                  separators=(",", ":")) if config.schedule else ""
    return flat


CONFIG = tuple(_config_columns(Config()))
COLUMNS = IDENTITY + CONFIG + ("trial",) + RESULTS + CLAIRVOYANT
# what a table written before a column existed reads in its place
_NOT_MEASURED = {c: math.nan for c in ("poa_mean", "poa_p5", "poa_min") + CLAIRVOYANT} | {"poa_steps": 0}
_TEXT = {"sweep", "panel", "parameter", "value", "policy", "graph", "cell", "conflict", "spread",
         "planner_spread", "welfare", "ties", "timed_on", "schedule"}


def trial_record(result: EpisodeResult, timed_on: str) -> dict[str, Any]:
    """One trial's results, as cached and as the row's result columns; ``timed_on`` names the host
    whose clock measured its times (a cluster's worker, or this machine)."""
    steps = np.asarray(result.step_times, float)
    rounds = np.asarray(result.rounds, float)
    return {
        "packages": result.packages,
        "delivered": result.delivered,
        "late": result.late,
        "frac_late": result.frac_late,
        "wasted_trips": result.wasted_trips,
        "too_late_arrivals": result.too_late_arrivals,
        "dispatches": result.dispatches,
        "rejected": result.rejected,
        "planning_steps": int(steps.size),
        "step_time_total_s": float(steps.sum()),
        "step_time_mean_s": float(steps.mean()) if steps.size else math.nan,
        "step_time_median_s": float(np.median(steps)) if steps.size else math.nan,
        "step_time_max_s": float(steps.max()) if steps.size else math.nan,
        "rounds_mean": float(rounds.mean()) if rounds.size else math.nan,
        "rounds_max": int(rounds.max()) if rounds.size else 0,
        "wall_time_s": result.wall_time,
        # W/W* over the trial's planning steps (nan, 0 steps: not measured)
        **{k: math.nan if v is None else v for k, v in poa_summary([result.welfare or []]).items()},
        "timed_on": timed_on,
    }


def optimum_record(answer: Clairvoyant) -> dict[str, Any]:
    """One trial's clairvoyant optimum, as cached and as the row's optimum columns."""
    return {"optimum": answer.delivered, "optimum_bound": answer.bound, "optimum_proven": answer.proven,
            "optimum_solve_time_s": answer.solve_time_s}


def row(sweep: str, cell: Cell, trial: int, record: dict[str, Any],
        optimum: dict[str, Any] | None = None) -> dict[str, Any]:
    config = cell.config
    identity = {"sweep": sweep, "panel": cell.panel, "parameter": cell.parameter, "value": cell.value,
                "policy": cell.policy, "graph": cell.graph, "undirected": config.undirected,
                "gamma": graphs.gamma(config.comm_graph()),
                "gamma_mean": float(np.mean(config.comm_schedule().gammas(config.horizon))), "cell": cell.key}
    return (identity | _config_columns(config) | {"trial": trial} | {k: record[k] for k in RESULTS}
            | {k: math.nan if optimum is None else optimum[k] for k in CLAIRVOYANT})


def write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    """The table, written beside its final name and renamed over it (never half a file)."""
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=COLUMNS)
        writer.writeheader()
        writer.writerows(rows)
    tmp.replace(path)


def _parse(column: str, text: str) -> Any:
    if column in _TEXT:
        return text
    if text in ("True", "False"):
        return text == "True"
    if column in _INTEGER_RESULTS or column in ("trial", "gamma"):
        return int(text)
    try:
        return int(text)
    except ValueError:
        return float(text) if text else math.nan


def read_csv(path: Path) -> list[dict[str, Any]]:
    """The table; a setting added since it was written reads as its default (which the older code ran),
    a result added since as not measured."""
    defaults = _config_columns(Config()) | _NOT_MEASURED
    with path.open(newline="") as f:
        return [defaults | {k: _parse(k, v) for k, v in r.items()} for r in csv.DictReader(f)]


def configuration(r: dict[str, Any]) -> tuple:
    """What a row's episode depended on apart from the policy (SCoBA's own parameters left out):
    rows of different panels with equal configurations are the same experiment."""
    return tuple(r[c] for c in ("graph", "undirected") + CONFIG if not c.startswith("scoba_"))


def under_rule(table: list[dict[str, Any]], ties: str) -> list[dict[str, Any]]:
    """The rows run under one tie rule (a sweep's cells repeat for every rule it lists)."""
    return [r for r in table if r["ties"] == ties]
