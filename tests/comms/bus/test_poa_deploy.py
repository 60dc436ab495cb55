"""``mrta run`` with the per-step optimum (``--poa``): the world process records each step's W and W*
as the in-process runner does, so the deployment reports the same ``poa_*`` keys as ``mrta simulate``
for the same seed, and its recording carries them (``mrta analyze``) and passes the audit, which
recomputes them. A real Zenoh router on loopback, started and stopped by ``mrta run`` itself."""

import json
import subprocess
import sys

import pytest
from pydantic import ValidationError

from agents.registry import load_config
from comms.bus import wire
from comms.local import run_episode
from comms.recording.read import read

pytestmark = pytest.mark.timeout(600)
SETTINGS = dict(poa=True, graph="ring", trials=2, horizon=60, arrivals_until=40)
FLAGS = ["--poa", "--graph", "ring", "--trials", "2", "--horizon", "60", "--arrivals-until", "40"]
POA = ("poa_mean", "poa_p5", "poa_min", "poa_steps", "poa_bound")


def mrta(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "comms.cli", *args], capture_output=True, text=True, timeout=timeout)


def test_run_reports_the_same_w_over_w_star_as_simulate(tmp_path):
    run = mrta("run", *FLAGS, "--logs", str(tmp_path), "--json")
    assert run.returncode == 0, run.stderr
    simulated = mrta("simulate", *FLAGS, "--workers", "1", "--json")
    assert simulated.returncode == 0, simulated.stderr
    deployed, local = json.loads(run.stdout), json.loads(simulated.stdout)
    assert local["poa_steps"] > 0 and local["poa_min"] < 1.0  # the ring graph loses welfare at some step
    assert {k: deployed[k] for k in POA} == {k: local[k] for k in POA}

    # per step, bit for bit, in the recording
    config = load_config(None, **SETTINGS)
    recorded = {m.trial: m for _, m in read(deployed["mcap"]).of(wire.ResultsMsg)}
    assert sorted(recorded) == [0, 1]
    for trial, msg in recorded.items():
        assert [tuple(step) for step in msg.welfare] == run_episode(config, trial).welfare

    analyzed = mrta("analyze", deployed["mcap"], "--json")
    assert analyzed.returncode == 0, analyzed.stderr
    assert {k: json.loads(analyzed.stdout)[k] for k in POA} == {k: local[k] for k in POA}
    audited = mrta("audit", deployed["mcap"], "--json")
    assert audited.returncode == 0, audited.stdout + audited.stderr


def _results(**fields) -> dict:
    return dict(trial=0, packages=1, delivered=0, wasted_trips=0, too_late_arrivals=0, dispatches=0, rejected=0,
                outcomes=(), step_times=(), rounds=(), wall_time=0.0) | fields


def test_a_results_message_cannot_claim_an_impossible_step():
    ok = wire.ResultsMsg(**_results(welfare=((3, 0.0, 0.5), (4, 0.5, 0.5))))
    assert wire.ResultsMsg.model_validate_json(ok.model_dump_json()) == ok
    assert wire.ResultsMsg.model_validate_json(wire.ResultsMsg(**_results()).model_dump_json()).welfare is None
    for step in ((5, 0.6, 0.5), (5, 0.0, 0.0), (5, -0.1, 0.5), (-1, 0.1, 0.5)):
        with pytest.raises(ValidationError):
            wire.ResultsMsg(**_results(welfare=(step,)))
