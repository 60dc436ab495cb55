"""``mrta bench``: the project's speed, only as ratios measured in the same run.

A planning step is one tick's planning by all hubs together (every turn taken, in every round;
in-process only hubs that can plan take one, so a tick where none can counts 0), timed around the
hubs' work only, on ticks with active packages (the reference protocol). Per
configuration and policy, the bench runs ``--repeats`` interleaved repeats of: the trials as ``mrta
simulate --workers 1`` runs them (one process, trial after trial), the plain loop of the same model
(:mod:`comms.plain`, IBR only) and, if given, an external reference command; the order within a
repeat alternates so that a drift of the machine's speed weighs on both sides alike. It reports
medians and [min-max] over the repeats and the load average of the machine, which is shared.

On a loaded machine a step's wall time includes the times the process waited for a core, which a
mean of microsecond steps cannot absorb. A trial is deterministic, so every repeat does the same work
in the same steps: the mean over steps of each step's *minimum* over the repeats is the figure least
touched by the load (``step_mean_min_s``), printed beside the plain mean.

Figures recorded elsewhere (the paper's code, measured once on another day) are printed as such,
labelled with where they come from, and never divided into this run's figures.
"""

from __future__ import annotations

import json
import os
import platform
import shlex
import subprocess
import time
from collections.abc import Callable

import numpy as np

from agents.registry import decentralised, load_config, params_of, spec
from comms.local import run_episode, run_trials
from comms.plain import plain_trial
from world.config import SimulationConfig
from world.summary import summarize

CONFIGS = ((5, 15), (5, 50), (10, 100))
# SCoBA's tree grows exponentially with its candidates (a 10-depot hub senses over 100 packages at the
# start): beyond the default configuration it runs with the reference's scaling-run parameters.

RECORDED_SOURCE = ("recorded, not measured in this run: the paper's public code, in shared/docs/reference-notes.md "
                   "(\"a second measurement, interleaved with this project on the same machine\": a two-core machine "
                   "like this one, 5 repeats; date not recorded there)")
# (depots, drones, policy) -> the paper's code's mean step s, wall per trial s, fraction late, and the
# ratio of mean step times paper's code / this project recorded then
RECORDED = {
    (5, 15, "ibr"): (0.54e-3, 0.28, 0.184, "16x [12-22]"),
    (5, 15, "edd"): (0.33e-3, 0.27, 0.238, "12x"),
    (5, 15, "hungarian"): (0.39e-3, 0.25, 0.240, "7.5x"),
    (5, 15, "scoba"): (7.0e-3, 1.2, 0.289, "36x"),
    (10, 100, "ibr"): (10.1e-3, 3.4, 0.003, "40x"),
    (10, 100, "edd"): (5.6e-3, 2.9, 0.012, "37x"),
    (10, 100, "hungarian"): (1.9e-3, 2.7, 0.054, "8.5x"),
}


def bench_config(depots: int, drones: int, policy: str, trials: int) -> SimulationConfig:
    at_scale = spec(policy).at_scale
    scaled = {policy: dict(at_scale)} if at_scale is not None and (depots, drones) != CONFIGS[0] else {}
    return load_config(policy=policy, depots=depots, drones=drones, trials=trials, **scaled)


def _load() -> float:
    with open("/proc/loadavg") as f:
        return float(f.read().split()[0])


def time_project(config: SimulationConfig) -> dict:
    """``mrta simulate --workers 1``: the trials one after another in this process."""
    started = time.perf_counter()
    results = run_trials(config, workers=1)
    wall = time.perf_counter() - started
    summary = summarize(results)
    return {"wall_per_trial_s": wall / config.trials, "step_mean_s": summary["step_time_mean_s"],
            "step_median_s": summary["step_time_median_s"],
            "busy_step_median_s": summary["step_time_busy_median_s"] or 0.0,
            "busy_steps": summary["busy_step_share"], "frac_late": summary["frac_late_mean"],
            "steps": [s for r in results for s in r.step_times]}


def time_plain(config: SimulationConfig) -> dict:
    started = time.perf_counter()
    steps = []
    for trial in range(config.trials):
        steps += plain_trial(config, trial)[1]
    wall = time.perf_counter() - started
    return {"wall_per_trial_s": wall / config.trials, "step_mean_s": float(np.mean(steps)), "steps": steps}


def time_command(command: str, config: SimulationConfig) -> dict:
    """An external command's wall time per trial; its last line of output may be a JSON object with
    ``step_mean_s`` (its mean time per planning step)."""
    words = {"depots": config.depots, "drones": config.drones, "policy": config.policy, "trials": config.trials}
    for word, value in words.items():
        command = command.replace("{" + word + "}", str(value))
    started = time.perf_counter()
    done = subprocess.run(command, shell=True, capture_output=True, text=True)
    wall = time.perf_counter() - started
    if done.returncode != 0:
        raise RuntimeError(f"the reference command failed (exit {done.returncode}): {shlex.quote(command)}")
    out = {"wall_per_trial_s": wall / config.trials, "step_mean_s": None, "steps": None}
    lines = done.stdout.strip().splitlines()
    try:
        reported = json.loads(lines[-1]) if lines else None
    except json.JSONDecodeError:
        reported = None
    if isinstance(reported, dict) and isinstance(reported.get("step_mean_s"), (int, float)):
        out["step_mean_s"] = float(reported["step_mean_s"])
    return out


def spread(values: list[float]) -> dict:
    return {"median": float(np.median(values)), "min": float(np.min(values)), "max": float(np.max(values))}


def measure(depots: int, drones: int, policy: str, trials: int, repeats: int = 5, reference_cmd: str | None = None,
            progress: Callable[[str], None] | None = None) -> dict:
    config = bench_config(depots, drones, policy, trials)
    run_episode(config, trials)  # warm caches and imports outside the timing
    sides: dict[str, Callable[[], dict]] = {"project": lambda: time_project(config)}
    if policy == "ibr":
        plain_trial(config, trials)
        sides["plain"] = lambda: time_plain(config)
    if reference_cmd:
        sides["reference"] = lambda: time_command(reference_cmd, config)
    runs: dict[str, list[dict]] = {name: [] for name in sides}
    loads = [_load()]
    for i in range(repeats):
        names = list(sides) if i % 2 == 0 else list(reversed(sides))
        for name in names:
            runs[name].append(sides[name]())
        loads.append(_load())
        if progress:
            progress(f"{depots}/{drones} {policy}: repeat {i + 1}/{repeats}")
    for name, side in runs.items():
        if side[0]["steps"] is not None:
            minima = float(np.mean(np.min([r["steps"] for r in side], axis=0)))
        for r in side:
            r.pop("steps")
        if side[0]["step_mean_s"] is not None and name != "reference":
            side[0]["step_mean_min_s"] = minima
    project = runs["project"]
    row = {
        "depots": depots, "drones": drones, "policy": policy, "ties": config.ties, "trials": trials,
        "repeats": repeats, "load": spread(loads),
        "step_mean_s": spread([r["step_mean_s"] for r in project]),
        "step_median_s": spread([r["step_median_s"] for r in project]),
        "busy_step_median_s": spread([r["busy_step_median_s"] for r in project]),
        "busy_steps": project[0]["busy_steps"],
        "step_mean_min_s": project[0]["step_mean_min_s"],
        "wall_per_trial_s": spread([r["wall_per_trial_s"] for r in project]),
        "frac_late": project[0]["frac_late"],
    }
    params = params_of(config)
    if params is not None:
        row["params"] = params.model_dump()
    for name in ("plain", "reference"):
        if name not in runs:
            continue
        other = runs[name]
        row[name] = {"wall_per_trial_s": spread([r["wall_per_trial_s"] for r in other]),
                     "wall_ratio": spread([o["wall_per_trial_s"] / p["wall_per_trial_s"]
                                           for o, p in zip(other, project)])}
        if all(o["step_mean_s"] is not None for o in other):
            row[name]["step_mean_s"] = spread([o["step_mean_s"] for o in other])
            row[name]["step_ratio"] = spread([o["step_mean_s"] / p["step_mean_s"] for o, p in zip(other, project)])
        if "step_mean_min_s" in other[0]:
            row[name]["step_mean_min_s"] = other[0]["step_mean_min_s"]
            row[name]["step_min_ratio"] = other[0]["step_mean_min_s"] / row["step_mean_min_s"]
    row["runs"] = runs
    return row


def _t(seconds: float, unit: float = 1e-6, suffix: str = "us") -> str:
    return f"{seconds / unit:.1f} {suffix}"


def _s(s: dict, unit: float = 1e-6, suffix: str = "us") -> str:
    return f"{_t(s['median'], unit, suffix)} [{s['min'] / unit:.1f}-{s['max'] / unit:.1f}]"


def _x(s: dict) -> str:
    return f"{s['median']:.2f}x [{s['min']:.2f}-{s['max']:.2f}]"


def machine() -> str:
    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            model = next((line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), model)
    except OSError:
        pass
    return f"{platform.node()}, {model}, {os.cpu_count()} cores, Python {platform.python_version()}"


def main(trials: int = 20, policies: list[str] | None = None, as_json: bool = False, configs=CONFIGS,
         repeats: int = 5, reference_cmd: str | None = None, progress: Callable[[str], None] | None = None) -> int:
    rows = [measure(d, n, p, trials, repeats, reference_cmd, progress)
            for d, n in configs for p in (policies or decentralised())]
    ibr = {(r["depots"], r["drones"]): r for r in rows if r["policy"] == "ibr"}
    for r in rows:
        base = ibr.get((r["depots"], r["drones"]))
        if spec(r["policy"]).global_view and base is not None:
            r["step_mean_over_ibr"] = r["step_mean_s"]["median"] / base["step_mean_s"]["median"]
            r["step_median_over_ibr"] = (r["busy_step_median_s"]["median"]
                                         / base["busy_step_median_s"]["median"])
        r["recorded"] = None
        if (key := (r["depots"], r["drones"], r["policy"])) in RECORDED:
            step, wall, late, ratio = RECORDED[key]
            r["recorded"] = {"source": RECORDED_SOURCE, "step_mean_s": step, "wall_per_trial_s": wall,
                             "frac_late": late, "step_ratio_then": ratio}
    if as_json:
        print(json.dumps(rows))
        return 0
    print(f"mrta bench: {repeats} interleaved repeats of {trials} trials per row, one process ({machine()})")
    print("medians over the repeats [min-max]; ratios = the other side's time / the project's, repeat by repeat")
    print("step min-mean: the mean over steps of each step's minimum over the repeats (the same work each repeat)")
    print("a step at which no hub can plan counts 0 in the means (the reference protocol); busy median: the "
          "median over the steps at which some hub took a turn (their share in brackets)")
    print(f"{'config':<8}{'policy':<11}{'step mean':>26}{'step min-mean':>15}{'busy median':>34}"
          f"{'wall per trial':>28}{'load':>18}")
    for r in rows:
        busy = f"{_s(r['busy_step_median_s'])} ({r['busy_steps']:.0%})"
        print(f"{str(r['depots']) + '/' + str(r['drones']):<8}{r['policy']:<11}"
              f"{_s(r['step_mean_s']):>26}{_t(r['step_mean_min_s']):>15}{busy:>34}"
              f"{_s(r['wall_per_trial_s'], 1e-3, 'ms'):>28}"
              f"{r['load']['median']:>8.2f} [{r['load']['min']:.1f}-{r['load']['max']:.1f}]")
    for name, label in (("plain", "the plain loop of the same model (comms/plain.py; centralised IBR over dicts)"),
                        ("reference", f"the reference command: {reference_cmd}")):
        measured = [r for r in rows if name in r]
        if not measured:
            continue
        print(f"beside {label}, same run")
        for r in measured:
            o = r[name]
            steps = (f"step mean {_s(o['step_mean_s'])}, ratio {_x(o['step_ratio'])}" if "step_ratio" in o
                     else "step: not reported")
            if "step_min_ratio" in o:
                steps += f"; step min-mean {_t(o['step_mean_min_s'])}, ratio {o['step_min_ratio']:.2f}x"
            print(f"{str(r['depots']) + '/' + str(r['drones']):<8}{r['policy']:<11}"
                  f"wall per trial {_s(o['wall_per_trial_s'], 1e-3, 'ms')}, "
                  f"ratio {_x(o['wall_ratio'])}; {steps}")
    scoba = [r for r in rows if "step_mean_over_ibr" in r]
    if scoba:
        print("global-view policy / IBR time per planning step (median: of the busy steps), same run "
              "(the paper: about two orders of magnitude)")
        for r in scoba:
            shown = ", ".join(f"{k} {v}" for k, v in r.get("params", {}).items())
            print(f"{str(r['depots']) + '/' + str(r['drones']):<8}{r['policy']:<11}"
                  f"mean {r['step_mean_over_ibr']:.1f}x, "
                  f"median {r['step_median_over_ibr']:.1f}x  ({shown})")
    recorded = [r for r in rows if r["recorded"]]
    if recorded:
        print(RECORDED_SOURCE + ":")
        for r in recorded:
            rec = r["recorded"]
            print(f"{str(r['depots']) + '/' + str(r['drones']):<8}{r['policy']:<11}"
                  f"step mean {rec['step_mean_s'] * 1e3:.2f} ms, wall per "
                  f"trial {rec['wall_per_trial_s']:.2f} s, late {rec['frac_late']:.3f}; ratio to this project then "
                  f"{rec['step_ratio_then']}")
    return 0


def measure_deployment(depots: int, drones: int, policy: str = "ibr", trials: int = 1, viz: bool = True) -> dict:
    """One ``mrta run`` in lockstep (router, recorder, world and one process per hub on loopback):
    ticks per second of the world's loop (start-up excluded), the seconds from its start to its
    results, and the same episodes in-process beside it."""
    import tempfile
    from pathlib import Path

    from comms.deploy.deployment import Deployment

    config = load_config(policy=policy, depots=depots, drones=drones, trials=trials)
    load = _load()
    started = time.perf_counter()
    with tempfile.TemporaryDirectory() as logs, Deployment(config, logs=Path(logs), viz=viz) as d:
        deployed = d.results()
        run_s = time.perf_counter() - started
    local = [run_episode(config, trial) for trial in range(trials)]
    ticks = config.horizon * trials
    deploy_s = sum(r.wall_time for r in deployed)
    local_s = sum(r.wall_time for r in local)
    return {"ticks": ticks, "deploy_ticks_per_s": ticks / deploy_s, "simulate_ticks_per_s": ticks / local_s,
            "overhead_per_tick_s": (deploy_s - local_s) / ticks, "run_s": run_s, "load": load,
            "same_outcomes": all(a.outcomes == m.core().outcomes for a, m in zip(local, deployed))}


def deploy_main(policies: list[str] | None = None, as_json: bool = False, configs=CONFIGS, repeats: int = 3,
                progress: Callable[[str], None] | None = None) -> int:
    """Per configuration, policy and map topics on and off, ``repeats`` interleaved runs (the rows
    in turn, repeat after repeat); medians [min-max] over them. A first run, not counted, starts the
    role server and makes this process's imports, which no counted run's start then includes
    (``mrta run`` starts the server while it imports)."""
    rows = [(d, n, p, viz) for d, n in configs for p in (policies or ["ibr"]) for viz in (True, False)]
    runs: list[list[dict]] = [[] for _ in rows]
    if progress is not None:
        progress("a first run, not counted")
    measure_deployment(*rows[0][:3], viz=rows[0][3])
    for k in range(repeats):
        for i, (depots, drones, policy, viz) in enumerate(rows):
            if progress is not None:
                progress(f"repeat {k + 1}/{repeats}: {depots}/{drones} {policy}, map topics {'on' if viz else 'off'}")
            runs[i].append(measure_deployment(depots, drones, policy, viz=viz))
    out = []
    for (depots, drones, policy, viz), measured in zip(rows, runs):
        row = {"depots": depots, "drones": drones, "policy": policy, "viz": viz, "ticks": measured[0]["ticks"],
               "repeats": repeats,
               "same_outcomes": all(m["same_outcomes"] for m in measured), "runs": measured}
        for key in ("deploy_ticks_per_s", "simulate_ticks_per_s", "overhead_per_tick_s", "run_s", "load"):
            row[key] = spread([m[key] for m in measured])
        out.append(row)
    if as_json:
        print(json.dumps(out))
        return 0
    print(f"mrta run in lockstep (router, recorder, world and one process per hub on loopback), one trial per run, "
          f"the role server already running; medians [min-max] over {repeats} interleaved repeat(s)")
    print(f"{'config':<8}{'policy':<11}{'map topics':<12}{'run ticks/s':>20}{'simulate ticks/s':>22}"
          f"{'start to results':>22}{'same':>6}{'load':>18}")
    for r in out:
        ticks, sim, run_s, load = r["deploy_ticks_per_s"], r["simulate_ticks_per_s"], r["run_s"], r["load"]
        print(f"{str(r['depots']) + '/' + str(r['drones']):<8}{r['policy']:<11}{'on' if r['viz'] else 'off':<12}"
              f"{ticks['median']:>8.0f} [{ticks['min']:.0f}-{ticks['max']:.0f}]"
              f"{sim['median']:>10.0f} [{sim['min']:.0f}-{sim['max']:.0f}]"
              f"{run_s['median']:>12.2f} s [{run_s['min']:.1f}-{run_s['max']:.1f}]"
              f"{'yes' if r['same_outcomes'] else 'NO':>6}{load['median']:>8.2f} [{load['min']:.1f}-{load['max']:.1f}]")
    return 0
    print("mrta run in lockstep (router, recorder, world and one process per hub on loopback)")
    print(f"{'config':<8}{'policy':<11}{'map topics':<12}{'run ticks/s':>12}{'simulate ticks/s':>18}"
          f"{'overhead/tick':>15}{'same':>6}")
    for r in rows:
        print(f"{str(r['depots']) + '/' + str(r['drones']):<8}{r['policy']:<11}"
              f"{'on' if r['viz'] else 'off':<12}{r['deploy_ticks_per_s']:>12.0f}"
              f"{r['simulate_ticks_per_s']:>18.0f}{r['overhead_per_tick_s'] * 1e3:>12.2f} ms"
              f"{'yes' if r['same_outcomes'] else 'NO':>6}")
    return 0
