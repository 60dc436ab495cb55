"""Sweeps and batches on a real Dask cluster: a scheduler and two workers started here on loopback,
their CSV compared with this machine's pool's, and one worker SIGKILLed in the middle of a sweep."""

import contextlib
import csv
import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from comms import cli
from comms.cluster import DaskCluster, Executor, LocalPool
from comms.experiments import rows
from comms.experiments.run import run_sweep
from comms.experiments.sweep import load_sweep

TRIALS = 27 * 3 * 3  # fig4 --quick: 27 configurations of 3 trials, under each of the 3 tie rules
STARTUP_S = 30


def mrta(*args: str, timeout: float = 90) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "comms.cli", *args], capture_output=True, text=True, timeout=timeout)


def _wait_for(log: Path, pattern: str, proc: subprocess.Popen) -> re.Match:
    deadline = time.monotonic() + STARTUP_S
    while time.monotonic() < deadline:
        found = re.search(pattern, log.read_text())
        if found:
            return found
        assert proc.poll() is None, f"{proc.args} exited {proc.returncode}:\n{log.read_text()}"
        time.sleep(0.05)
    raise AssertionError(f"no {pattern!r} within {STARTUP_S} s in {log}:\n{log.read_text()}")


@contextlib.contextmanager
def dask_cluster(folder: Path, workers: int = 2) -> Iterator[tuple[str, list[subprocess.Popen]]]:
    """``dask scheduler`` and ``workers`` × ``dask worker`` (one thread, no nanny) on 127.0.0.1 and
    free ports (their HTTP servers too); all killed on the way out, whatever happened."""
    procs: list[subprocess.Popen] = []

    def start(name: str, *args: str) -> tuple[subprocess.Popen, Path]:
        log = folder / f"{name}.log"
        proc = subprocess.Popen([sys.executable, "-m", "dask", *args], stdout=subprocess.DEVNULL,
                                stderr=log.open("w"), cwd=folder, env=os.environ | {"DASK_TEMPORARY_DIRECTORY": str(folder)})
        procs.append(proc)
        return proc, log

    try:
        # the idle and death timeouts end a scheduler and workers that outlive a killed test run
        scheduler, log = start("scheduler", "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                               "--dashboard-address", "127.0.0.1:0", "--idle-timeout", "120")
        address = _wait_for(log, r"Scheduler at:\s+(tcp://127\.0\.0\.1:\d+)", scheduler)[1]
        started = [start(f"worker{i}", "worker", address, "--host", "127.0.0.1", "--nthreads", "1", "--no-nanny",
                         "--no-dashboard", "--dashboard-address", "127.0.0.1:0", "--name", f"worker{i}",
                         "--death-timeout", "20") for i in range(workers)]
        for proc, log in started:
            _wait_for(log, r"Registered to:", proc)
        yield address, [proc for proc, _ in started]
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
        for proc in procs:
            proc.wait(timeout=10)


def _table(path: Path) -> list[dict[str, str]]:
    """The CSV as text, timing columns left out: what must not depend on where the trials ran."""
    with path.open(newline="") as f:
        return [{k: v for k, v in r.items() if k not in rows.TIMING} for r in csv.DictReader(f)]


@pytest.fixture(scope="module")
def local_csv(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("local")
    done = mrta("sweep", "fig4", "--quick", "--out", str(out), "--json")
    assert done.returncode == 0, done.stderr
    return out / "fig4-quick.csv"


@pytest.fixture(scope="module")
def cluster(tmp_path_factory) -> Iterator[str]:
    with dask_cluster(tmp_path_factory.mktemp("cluster")) as (address, _):
        yield address


@pytest.mark.parametrize("kind", ["pool", "dask"])
def test_an_executor_gives_every_job_once(kind, cluster):
    executor = LocalPool(2) if kind == "pool" else DaskCluster(cluster)
    try:
        done = list(executor.run(abs, range(-45, 0)))
    finally:
        executor.close()
    assert sorted(i for i, _ in done) == list(range(45)) and all(result == 45 - i for i, result in done)


class LastFirst:
    """An executor that finishes the jobs in reverse order, as a cluster may."""

    name, cores = "last first", 1

    def run(self, fn, jobs):
        return reversed(list(LocalPool(1).run(fn, jobs)))

    def close(self) -> None:
        pass


def test_a_sweep_whose_trials_finish_in_any_order_writes_the_same_csv(local_csv, tmp_path):
    executor: Executor = LastFirst()
    done = run_sweep(load_sweep("fig4"), tmp_path, quick=True, executor=executor)
    assert (done.trials_run, done.executor) == (TRIALS, "last first")
    assert _table(tmp_path / "fig4-quick.csv") == _table(local_csv)


def test_a_sweep_on_a_cluster_writes_the_local_runs_csv(cluster, local_csv, tmp_path):
    done = mrta("sweep", "fig4", "--quick", "--out", str(tmp_path), "--cluster", cluster, "--json")
    assert done.returncode == 0, done.stderr
    run = json.loads(done.stdout)
    assert (run["run"], run["trials_run"], run["rows"], run["cpus"]) == (27 * 3, TRIALS, TRIALS, 2)
    assert run["executor"] == f"dask {cluster}"
    assert json.loads((tmp_path / "fig4-quick.sweep.json").read_text())["executor"] == run["executor"]
    assert _table(tmp_path / "fig4-quick.csv") == _table(local_csv) and len(_table(local_csv)) == TRIALS
    timed = rows.read_csv(tmp_path / "fig4-quick.csv")
    assert {r["timed_on"] for r in timed} == {socket.gethostname()}
    assert all(r["step_time_mean_s"] > 0 and r["wall_time_s"] > 0 for r in timed)
    assert len(list((tmp_path / "cache-quick").glob("*.json"))) == 27 * 3 and not list(tmp_path.glob("**/*.tmp"))

    again = mrta("sweep", "fig4", "--quick", "--out", str(tmp_path), "--cluster", cluster, "--json")
    assert (json.loads(again.stdout)["trials_run"], json.loads(again.stdout)["written"]) == (0, False)


@pytest.mark.parametrize("command", [["simulate", "--policy", "hungarian"], ["compare", "--policies", "ibr,edd"]])
def test_simulate_and_compare_on_a_cluster_give_the_local_results(cluster, command):
    args = [*command, "--trials", "4", "--horizon", "40", "--json"]
    local, remote = mrta(*args, "--workers", "1"), mrta(*args, "--cluster", cluster)
    assert local.returncode == remote.returncode == 0, remote.stderr

    def untimed(value):
        if isinstance(value, dict):
            return {k: untimed(v) for k, v in value.items() if "time" not in k and not k.endswith("_per_s")}
        return value

    assert untimed(json.loads(remote.stdout)) == untimed(json.loads(local.stdout))


def test_a_worker_killed_mid_sweep_changes_nothing(local_csv, tmp_path):
    cache = tmp_path / "out" / "cache-quick"
    with dask_cluster(tmp_path, workers=2) as (address, workers):
        sweep = subprocess.Popen([sys.executable, "-m", "comms.cli", "sweep", "fig4", "--quick", "--out",
                                  str(tmp_path / "out"), "--cluster", address, "--json"],
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            deadline = time.monotonic() + 60
            while len(list(cache.glob("*.json"))) < 3 and sweep.poll() is None and time.monotonic() < deadline:
                time.sleep(0.01)
            cached_at_kill = len(list(cache.glob("*.json")))
            assert sweep.poll() is None and 3 <= cached_at_kill < 27, "the sweep was not under way"
            os.kill(workers[0].pid, signal.SIGKILL)
            out, err = sweep.communicate(timeout=60)
        finally:
            if sweep.poll() is None:
                sweep.kill()
                sweep.wait()
        assert workers[0].wait(timeout=5) == -signal.SIGKILL and workers[1].poll() is None
    assert sweep.returncode == 0, err
    run = json.loads(out)
    assert (run["run"], run["trials_run"], run["rows"]) == (27 * 3, TRIALS, TRIALS)
    assert _table(tmp_path / "out" / "fig4-quick.csv") == _table(local_csv)
    scheduler_log = (tmp_path / "scheduler.log").read_text()
    assert re.search(r"Remove worker .*worker0", scheduler_log), scheduler_log


def test_an_unreachable_scheduler_exits_2_before_any_work(tmp_path):
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    started = time.monotonic()
    done = mrta("sweep", "fig4", "--quick", "--out", str(tmp_path / "out"), "--cluster", f"tcp://127.0.0.1:{port}")
    assert done.returncode == 2 and time.monotonic() - started < 20
    assert done.stderr.count("\n") == 1 and "cannot reach the Dask scheduler" in done.stderr
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("argv, message", [
    (["sweep", "fig4", "--out", "x", "--cluster", "localhost:8786"], "expected 'local' or tcp://HOST:PORT"),
    (["simulate", "--cluster", "tcp://127.0.0.1"], "expected 'local' or tcp://HOST:PORT"),
    (["compare", "--cluster", "tcp://127.0.0.1:8786", "--workers", "2"], "--workers sets this machine's processes"),
])
def test_bad_cluster_flags_exit_2_with_one_line(argv, message, capsys):
    try:
        status = cli.main(argv)
    except SystemExit as e:  # argparse's own check of the flag's form
        status = e.code
    assert status == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
