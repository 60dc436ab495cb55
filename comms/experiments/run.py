"""Running a sweep: the trials of every cell over the cores or a Dask cluster (:mod:`comms.cluster`),
each finished cell cached on disk by this process (workers only compute).

The cache holds one JSON file per distinct configuration, named by its hash (so changing any setting
recomputes the cell, and cells of different panels with the same configuration run once), written to
a temporary file and renamed: an interrupted sweep leaves only whole cells, and the next run resumes
with the first missing one. ``--quick`` has its own cache folder and output names. With
``clairvoyant = true``, the clairvoyant optima of each distinct world's trials are one more file
(``clairvoyant-<hash>.json``, by the world's settings and the time limit), run on the same executor.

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
from comms.experiments.sweep import Sweep, SweepError, cells, description_key, world_settings
from comms.local import run_timed
from world.config import SimulationConfig

META_SUFFIX = ".sweep.json"
FIGURE_FORMATS = ("png", "svg")


def _write_atomically(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)


class Cache:
    """Finished batches: per description (a configuration), the records of its trials in trial order;
    ``prefix`` names a kind of batch, ``columns`` what each record must hold."""

    def __init__(self, folder: Path, prefix: str = "", columns: tuple[str, ...] = rows.RESULTS) -> None:
        self.folder = folder
        self.prefix = prefix
        self.columns = columns

    def _path(self, description: dict[str, Any]) -> Path:
        return self.folder / f"{self.prefix}{description_key(description)}.json"

    def get(self, description: dict[str, Any], trials: int) -> list[dict[str, Any]] | None:
        try:
            data = json.loads(self._path(description).read_text())
        except (FileNotFoundError, json.JSONDecodeError):
            return None
        if data.get("config") != description or len(data.get("trials", ())) != trials:
            return None
        if not all(r.keys() >= set(self.columns) for r in data["trials"]):  # cached before a column was added
            return None
        return data["trials"]

    def put(self, description: dict[str, Any], records: list[dict[str, Any]]) -> None:
        self.folder.mkdir(parents=True, exist_ok=True)
        _write_atomically(self._path(description), json.dumps({"config": description, "trials": records}))


@dataclass(frozen=True)
class Batch:
    """The jobs of one cache entry: a configuration's trials, or the clairvoyant optima of a world's trials."""

    cache: Cache
    description: dict[str, Any]
    config: SimulationConfig
    time_limit_s: float | None = None  # None: run the episodes; else solve the worlds

    def jobs(self) -> list[tuple[SimulationConfig, int, float | None]]:
        return [(self.config, trial, self.time_limit_s) for trial in range(self.config.trials)]

    def cached(self) -> list[dict[str, Any]] | None:
        return self.cache.get(self.description, self.config.trials)

    def stored(self) -> list[dict[str, Any]]:
        """The cached records, which must be there (once every batch has run)."""
        records = self.cached()
        if records is None:
            raise RuntimeError(f"the cache lost the trials of {self.description}")
        return records


def episodes(cache: Cache, config: SimulationConfig) -> Batch:
    return Batch(cache, config.model_dump(mode="json"), config)


def optima(cache: Cache, config: SimulationConfig, time_limit_s: float) -> Batch:
    """The clairvoyant optima of the configuration's worlds (shared by every configuration on them)."""
    return Batch(cache, {"world": world_settings(config), "time_limit_s": time_limit_s}, config, time_limit_s)


def _job(job: tuple[SimulationConfig, int, float | None]) -> dict[str, Any]:
    config, trial, time_limit_s = job
    if time_limit_s is None:
        return rows.trial_record(run_timed(config, trial), socket.gethostname())
    from agents import setup
    from world.clairvoyant import solve

    return rows.optimum_record(solve(setup.world(config, trial), config.horizon, time_limit_s=time_limit_s,
                                     seed=config.seed))


def run_cells(pending: Iterable[Batch], executor: Executor, progress: Callable[[int, int], None] | None = None) -> int:
    """Run the jobs of every pending batch, caching each as soon as its last trial is in (in whatever
    order the executor finishes them); returns the number of jobs run."""
    pending = list(pending)
    jobs = [job for batch in pending for job in batch.jobs()]
    batch_of = [k for k, batch in enumerate(pending) for _ in range(batch.config.trials)]
    finished: dict[int, dict[int, dict[str, Any]]] = {}  # a batch's records so far, by trial
    for n, (i, record) in enumerate(executor.run(_job, jobs), 1):
        trial, k = jobs[i][1], batch_of[i]
        records = finished.setdefault(k, {})
        records[trial] = record
        batch = pending[k]
        if len(records) == batch.config.trials:
            batch.cache.put(batch.description, [records[t] for t in range(batch.config.trials)])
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
    worlds: int = 0  # distinct worlds solved for their clairvoyant optima (clairvoyant = true)
    worlds_run: int = 0  # of which computed by this invocation
    optima_solved: int = 0  # trials' worlds solved by this invocation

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
    if sweep.clairvoyant:
        try:
            import ortools  # noqa: F401
        except ImportError:
            raise SweepError(f"sweep {sweep.name}: clairvoyant = true needs OR-Tools: "
                             "pip install -e '.[optimum]'") from None
    executor = executor or LocalPool(workers)
    out.mkdir(parents=True, exist_ok=True)
    all_cells = cells(sweep, quick)
    folder = out / ("cache-quick" if quick else "cache")
    cache = Cache(folder)
    batches = {cell.key: episodes(cache, cell.config) for cell in all_cells}
    distinct = {key: b.config for key, b in batches.items()}
    optimum_of: dict[str, Batch] = {}  # per cell, its worlds' clairvoyant optima
    if sweep.clairvoyant:
        solutions = Cache(folder, "clairvoyant-", rows.CLAIRVOYANT)
        for cell in all_cells:
            optimum_of[cell.key] = optima(solutions, cell.config, sweep.clairvoyant_time_limit_s)
    worlds = {description_key(b.description): b for b in optimum_of.values()}
    pending = [b for b in batches.values() if b.cached() is None]
    pending_worlds = [b for b in worlds.values() if b.cached() is None]
    jobs_run = run_cells(pending + pending_worlds, executor, progress) if pending or pending_worlds else 0
    trials_run = sum(b.config.trials for b in pending)
    name = stem(sweep, quick)
    csv_path, meta_path = out / f"{name}.csv", out / f"{name}{META_SUFFIX}"
    figure_paths = [out / f"{name}.{fmt}" for fmt in FIGURE_FORMATS]
    definition = sweep.model_dump(mode="json")
    fingerprint = hashlib.sha256(json.dumps([definition, sorted(distinct)]).encode()).hexdigest()[:16]
    previous = _read_meta(meta_path)
    up_to_date = (not pending and not pending_worlds and previous.get("fingerprint") == fingerprint
                  and all(p.is_file() for p in [csv_path, *figure_paths]))

    def outcome(n_rows: int) -> SweepRun:
        return SweepRun(sweep.name, quick, len(all_cells), len(distinct), len(pending), len(distinct) - len(pending),
                        trials_run, n_rows, time.perf_counter() - started, executor.cores, not up_to_date,
                        csv_path.name, [p.name for p in figure_paths], executor.name, len(worlds),
                        len(pending_worlds), jobs_run - trials_run)

    if up_to_date:
        return outcome(previous["rows"])
    table = []
    for cell in all_cells:
        solved = optimum_of[cell.key].stored() if sweep.clairvoyant else None
        table += [rows.row(sweep.name, cell, trial, record, solved[trial] if solved else None)
                  for trial, record in enumerate(batches[cell.key].stored())]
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
