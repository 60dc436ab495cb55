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
from comms.recording.recorder import McapSink

pytestmark = pytest.mark.timeout(600)
SETTINGS = dict(poa=True, graph="ring", trials=2, horizon=60, arrivals_until=40)
FLAGS = ["--poa", "--graph", "ring", "--trials", "2", "--horizon", "60", "--arrivals-until", "40"]
POA = ("poa_mean", "poa_p5", "poa_min", "poa_steps", "poa_bound")


def mrta(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "comms.cli", *args], capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def deployed(tmp_path_factory):
    run = mrta("run", *FLAGS, "--logs", str(tmp_path_factory.mktemp("poa")), "--json")
    assert run.returncode == 0, run.stderr
    simulated = mrta("simulate", *FLAGS, "--workers", "1", "--json")
    assert simulated.returncode == 0, simulated.stderr
    return json.loads(run.stdout), json.loads(simulated.stdout)


def test_run_reports_the_same_w_over_w_star_as_simulate(deployed):
    run, local = deployed
    assert local["poa_steps"] > 0 and local["poa_min"] < 1.0  # the ring graph loses welfare at some step
    assert {k: run[k] for k in POA} == {k: local[k] for k in POA}

    # per step, bit for bit, in the recording
    config = load_config(None, **SETTINGS)
    recorded = {m.trial: m for _, m in read(run["mcap"]).of(wire.ResultsMsg)}
    assert sorted(recorded) == [0, 1]
    for trial, msg in recorded.items():
        assert [tuple(step) for step in msg.welfare] == run_episode(config, trial).welfare

    analyzed = mrta("analyze", run["mcap"], "--json")
    assert analyzed.returncode == 0, analyzed.stderr
    assert {k: json.loads(analyzed.stdout)[k] for k in POA} == {k: local[k] for k in POA}
    audited = mrta("audit", run["mcap"], "--json")
    assert audited.returncode == 0, audited.stdout + audited.stderr


def test_the_audit_recomputes_each_step_and_names_an_altered_one(deployed, tmp_path):
    rec = read(deployed[0]["mcap"])
    sink = McapSink(tmp_path / "altered.mcap", {"run": "copy"})
    for name, data in rec.metadata.items():
        if name != "mrta.run":
            sink.metadata(name, data)
    altered = 0
    for m in rec.messages:
        data = m.data
        if m.schema == "ResultsMsg" and not altered:
            msg = wire.ResultsMsg.model_validate_json(data)
            t, w, optimum = next(step for step in msg.welfare if step[1] > 0)
            # still a possible message (W <= W*), but not what the world's own accounting gives
            steps = tuple((t, w / 2, optimum) if step[0] == t else step for step in msg.welfare)
            data = msg.model_copy(update={"welfare": steps}).model_dump_json().encode()
            altered += 1
        sink.write(m.topic, m.schema, data, m.log_time, m.publish_time)
    sink.finish()
    assert altered == 1
    audited = mrta("audit", str(tmp_path / "altered.mcap"))
    assert audited.returncode == 1 and "the recorded results differ from the world's" in audited.stdout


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
