"""Where the trials of a batch run: this machine's process pool, or a Dask cluster (``--cluster``).

Every trial is a pure function of its configuration and its number, so where it runs changes only
what is timed; the caller gets the results back and alone writes files. Dask is imported only when a
cluster is asked for (the ``cluster`` extra).
"""

from __future__ import annotations

import logging
import multiprocessing
import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Protocol, TypeVar
from urllib.parse import urlsplit

from world.config import ConfigError

Job = TypeVar("Job")
Result = TypeVar("Result")

LOCAL = "local"
# jobs sent to a worker together: a Dask task costs milliseconds of scheduler and worker time (a
# process pool's chunk less), a trial tens to hundreds; few enough that one lost worker or one last
# batch costs a few seconds at most
MAX_BATCH = 10
# an unreachable scheduler must fail before any work, not after the client's default of 30 s
CONNECT_TIMEOUT_S = 5.0
# A worker's housekeeping threads (profiler every 10 ms, loop health every 20 ms, monitors) take the
# GIL from the trial: about 15 % more CPU per trial than in the process pool with Dask's defaults,
# a few % with these. Nothing here needs the dashboard's profiles or fine-grained metrics.
QUIET_WORKER = {"distributed.worker.profile.enabled": False, "distributed.admin.tick.interval": "1s",
                "distributed.admin.system-monitor.interval": "5s", "distributed.worker.memory.monitor-interval": "1s"}


class Executor(Protocol):
    """Runs a pure function over jobs."""

    name: str  # how the trials ran, for a run's description
    cores: int  # processes (threads, on a cluster) running jobs at once

    def run(self, fn: Callable[[Job], Result], jobs: Sequence[Job]) -> Iterator[tuple[int, Result]]:
        """(index of the job, its result) as each job finishes, each index exactly once; jobs left
        when the iterator is closed early are cancelled."""
        ...

    def close(self) -> None: ...


class LocalPool:
    """This machine's cores: spawned processes, or this process for one worker; results in job order."""

    name = "local"

    def __init__(self, workers: int | None = None) -> None:
        self.cores = workers or os.cpu_count() or 1

    def run(self, fn: Callable[[Job], Result], jobs: Sequence[Job]) -> Iterator[tuple[int, Result]]:
        workers = min(self.cores, len(jobs))
        if workers <= 1:
            yield from enumerate(map(fn, jobs))
            return
        # spawn, never fork: a parent that has a Zenoh session open must not fork.
        pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"))
        try:
            yield from enumerate(pool.map(fn, jobs, chunksize=batch_size(len(jobs), workers)))
        finally:
            # an interrupted batch must not run the remaining jobs on its way out
            pool.shutdown(wait=True, cancel_futures=True)

    def close(self) -> None:
        pass


class DaskCluster:
    """The workers of a Dask scheduler: a ``LocalCluster`` of ``workers`` single-threaded processes
    started here, or an existing scheduler at ``tcp://HOST:PORT`` and whatever workers it has."""

    def __init__(self, address: str, workers: int | None = None) -> None:
        try:
            import dask
            import distributed
        except ImportError:
            raise ConfigError("--cluster needs Dask's distributed scheduler: pip install -e '.[cluster]'") from None
        self._distributed = distributed
        self._local = self._client = None
        if address == LOCAL:
            self.name = "dask LocalCluster"
            # loopback only; the scheduler's HTTP server (health, metrics) on a free port, not 8787;
            # the workers take the configuration in force when their nannies are made; warnings about
            # their own life cycle (slow to stop, tasks cancelled by Ctrl-C) are not the user's business
            with dask.config.set(QUIET_WORKER):
                self._local = distributed.LocalCluster(
                    n_workers=workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                    host="127.0.0.1", dashboard_address=None, scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                    silence_logs=logging.ERROR)
            address = self._local.scheduler_address
        else:
            self.name = f"dask {address}"
        try:
            self._client = _client(distributed, address)
        except ConfigError:
            self.close()
            raise
        self.cores = sum(self._client.nthreads().values())

    def run(self, fn: Callable[[Job], Result], jobs: Sequence[Job]) -> Iterator[tuple[int, Result]]:
        client = self._client
        if client is None:
            raise RuntimeError(f"{self.name} is closed")
        size = batch_size(len(jobs), self.cores)
        starts = range(0, len(jobs), size)
        futures = client.map(_batch, [fn] * len(starts), [jobs[i:i + size] for i in starts], pure=False)
        first = {future.key: i for future, i in zip(futures, starts)}
        try:
            # a batch whose worker died is run again by the scheduler; its future still finishes once
            for future, results in self._distributed.as_completed(futures, with_results=True, loop=client.loop):
                yield from enumerate(results, first[future.key])
        finally:
            client.cancel(futures)

    def close(self) -> None:
        if self._client is not None:
            self._client.close()
        if self._local is not None:
            self._local.close()


def batch_size(jobs: int, cores: int) -> int:
    """Jobs per task: at most MAX_BATCH, and at least four tasks per core while there are jobs enough."""
    return max(1, min(MAX_BATCH, jobs // (4 * cores)))


def _batch(fn: Callable[[Job], Result], jobs: Sequence[Job]) -> list[Result]:
    return [fn(job) for job in jobs]


def _client(distributed, address: str):
    try:
        client = distributed.Client(address, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
    except (OSError, TimeoutError):
        raise ConfigError(f"cannot reach the Dask scheduler at {address} (waited {CONNECT_TIMEOUT_S:g} s)") from None
    try:
        client.wait_for_workers(1, timeout=CONNECT_TIMEOUT_S)
    except TimeoutError:
        client.close()
        raise ConfigError(f"the Dask scheduler at {address} has no workers (waited {CONNECT_TIMEOUT_S:g} s)") from None
    return client


def address(text: str) -> str:
    """A ``--cluster`` value: ``local`` or ``tcp://HOST:PORT``."""
    if text == LOCAL:
        return text
    parts = urlsplit(text)
    try:
        port = parts.port
    except ValueError:
        port = None
    if parts.scheme != "tcp" or not parts.hostname or port is None or parts.path or parts.query:
        raise ValueError(f"expected 'local' or tcp://HOST:PORT, got {text!r}")
    return text


def connect(cluster: str | None, workers: int | None = None) -> Executor:
    """The executor a command's ``--cluster`` and ``--workers`` ask for; fails (ConfigError, one line)
    before any work when the scheduler cannot be reached."""
    if cluster is None:
        return LocalPool(workers)
    if cluster != LOCAL and workers is not None:
        raise ConfigError("--workers sets this machine's processes; a scheduler's workers are set where they start")
    return DaskCluster(cluster, workers)
