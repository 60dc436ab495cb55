"""Running a sweep: the trials of every cell over the cores or a Dask cluster (:mod:`comms.cluster`),
each finished cell cached on disk by this process (workers only compute).

The cache holds one JSON file per distinct configuration, named by its hash (so changing any setting
recomputes the cell, and cells of different panels with the same configuration run once), written to
a temporary file and renamed: an interrupted sweep leaves only whole cells, and the next run resumes
with the first missing one. ``--quick`` has its own cache folder and output names.

A sweep writes, in its output folder, ``<name>.csv`` (one row per cell and trial), the figure as
``<name>.png`` and ``<name>.svg``, and ``<name>.sweep.json`` (the sweep's definition and how the run
went, read by the report); ``--quick`` writes ``<name>-quick.*``.
"""

from __future__ import annotations

import hashlib
import json
import socket
import time
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from comms.cluster import Executor, LocalPool
from comms.experiments import rows
from comms.experiments.sweep import Sweep, cells, config_key
from comms.local import run_episode
from world.config import SimulationConfig

META_SUFFIX = ".sweep.json"
FIGURE_FORMATS = ("png", "svg")


def _write_atomically(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)


class Cache:
    """Finished cells: per configuration, the results of its trials in trial order."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder

    def _path(self, config: SimulationConfig) -> Path:
        return self.folder / f"{config_key(config)}.json"

    def get(self, config: SimulationConfig) -> list[dict[str, Any]] | None:
        try:
            data = json.loads(self._path(config).read_text())
        except (FileNotFoundError, json.JSONDecodeError):
            return None
        if data.get("config") != config.model_dump(mode="json") or len(data.get("trials", ())) != config.trials:
            return None
        if not all(r.keys() >= set(rows.RESULTS) for r in data["trials"]):  # cached before a column was added
            return None
        return data["trials"]

    def stored(self, config: SimulationConfig) -> list[dict[str, Any]]:
        """The trials of a configuration that has run."""
        found = self.get(config)
        if found is None:
            raise RuntimeError(f"the cache lacks the trials of {self._path(config)}")
        return found

    def put(self, config: SimulationConfig, records: list[dict[str, Any]]) -> None:
        self.folder.mkdir(parents=True, exist_ok=True)
        _write_atomically(self._path(config), json.dumps({"config": config.model_dump(mode="json"), "trials": records}))


def _trial(job: tuple[SimulationConfig, int]) -> dict[str, Any]:
    return rows.trial_record(run_episode(*job), socket.gethostname())


def run_cells(pending: Iterable[SimulationConfig], cache: Cache, executor: Executor,
              progress: Callable[[int, int], None] | None = None) -> int:
    """Run the trials of every pending configuration, caching each as soon as its last trial is in
    (in whatever order the executor finishes them); returns the number of trials run."""
    pending = list(pending)
    jobs = [(config, trial) for config in pending for trial in range(config.trials)]
    cell_of = [k for k, config in enumerate(pending) for _ in range(config.trials)]
    finished: dict[int, dict[int, dict[str, Any]]] = {}  # a configuration's records so far, by trial
    for n, (i, record) in enumerate(executor.run(_trial, jobs), 1):
        (config, trial), k = jobs[i], cell_of[i]
        records = finished.setdefault(k, {})
        records[trial] = record
        if len(records) == config.trials:
            cache.put(config, [records[t] for t in range(config.trials)])
            del finished[k]
        if progress:
            progress(n, len(jobs))
    return len(jobs)


@dataclass(frozen=True)
class SweepRun:
    """What one ``mrta sweep`` did."""

    sweep: str
    quick: bool
    cells: int
    configurations: int
    run: int  # configurations computed by this invocation
    cached: int  # configurations found in the cache
    trials_run: int
    rows: int
    wall_time_s: float
    cpus: int
    written: bool  # False when every output was already up to date
    csv: str
    figures: list[str]
    executor: str  # where the trials ran; each trial's timing columns were measured on its timed_on host

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def stem(sweep: Sweep, quick: bool) -> str:
    return sweep.name + ("-quick" if quick else "")


def run_sweep(sweep: Sweep, out: Path, *, quick: bool = False, workers: int | None = None,
              executor: Executor | None = None, progress: Callable[[int, int], None] | None = None) -> SweepRun:
    """Run what the cache lacks on ``executor`` (default: ``workers`` processes here), then write the
    table, the figure and the run's description (unless nothing ran and they are already there for
    this very sweep)."""
    started = time.perf_counter()
    executor = executor or LocalPool(workers)
    out.mkdir(parents=True, exist_ok=True)
    all_cells = cells(sweep, quick)
    distinct = {cell.key: cell.config for cell in all_cells}
    cache = Cache(out / ("cache-quick" if quick else "cache"))
    pending = [config for config in distinct.values() if cache.get(config) is None]
    trials_run = run_cells(pending, cache, executor, progress) if pending else 0
    name = stem(sweep, quick)
    csv_path, meta_path = out / f"{name}.csv", out / f"{name}{META_SUFFIX}"
    figure_paths = [out / f"{name}.{fmt}" for fmt in FIGURE_FORMATS]
    definition = sweep.model_dump(mode="json")
    fingerprint = hashlib.sha256(json.dumps([definition, sorted(distinct)]).encode()).hexdigest()[:16]
    previous = _read_meta(meta_path)
    up_to_date = (not pending and previous.get("fingerprint") == fingerprint
                  and all(p.is_file() for p in [csv_path, *figure_paths]))

    def outcome(n_rows: int) -> SweepRun:
        return SweepRun(sweep.name, quick, len(all_cells), len(distinct), len(pending), len(distinct) - len(pending),
                        trials_run, n_rows, time.perf_counter() - started, executor.cores, not up_to_date,
                        csv_path.name, [p.name for p in figure_paths], executor.name)

    if up_to_date:
        return outcome(previous["rows"])
    table = [rows.row(sweep.name, cell, trial, record)
             for cell in all_cells for trial, record in enumerate(cache.stored(cell.config))]
    rows.write_csv(csv_path, table)
    # imported here: matplotlib costs a second, which neither an up-to-date sweep nor a worker needs
    from comms.experiments import plots

    plots.draw(sweep, rows.under_rule(table, sweep.ties[0]), figure_paths)
    result = outcome(len(table))
    _write_atomically(meta_path, json.dumps(result.to_json() | {"fingerprint": fingerprint, "definition": definition},
                                            indent=1))
    return result


def _read_meta(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return {}


def find_runs(folder: Path) -> list[tuple[Sweep, dict[str, Any], Path]]:
    """The sweeps whose results lie in ``folder`` or its subfolders, a full run preferred to a quick one
    of the same sweep: (sweep, run description, output folder)."""
    found: dict[str, tuple[Sweep, dict[str, Any], Path]] = {}
    for meta_path in sorted(folder.glob(f"*{META_SUFFIX}")) + sorted(folder.glob(f"*/*{META_SUFFIX}")):
        meta = _read_meta(meta_path)
        if "definition" not in meta:
            continue
        sweep = Sweep.model_validate(meta["definition"])
        if sweep.name in found and not found[sweep.name][1]["quick"] and meta["quick"]:
            continue
        found[sweep.name] = (sweep, meta, meta_path.parent)
    return list(found.values())
