"""A graph schedule on a real Zenoh router (loopback, free port, scouting off): the same outcomes as
in-process across every change, and the router's rules for every period, made up front, let a hub
hear another only while an edge of the graph in force allows it.

Every test bounds its time, and the Deployment context stops every process even when a test fails."""

import json

import pytest
import zenoh

from agents.registry import load_config as load
from comms.bus import wire
from comms.deploy.deployment import Deployment
from comms.local import run_episode
from comms.recording.analysis import analyze
from comms.recording.audit import audit
from comms.recording.plots import draw_timeline
from comms.recording.read import read

pytestmark = pytest.mark.timeout(180)
CHANGES = [{"at": 7, "graph": "ring"}, {"at": 15, "graph": "gamma5", "add": [[1, 3]]},
           {"at": 25, "remove": [[1, 3]], "add": [[3, 1]]}, {"at": 35, "graph": "complete", "remove": [[2, 1]]}]
# hub 1 observes hub 3 in periods 0 (complete) and 2 (ring plus 1 -> 3), not in 1 (ring) nor 3
SPY_CHANGES = [{"at": 15, "graph": "ring"}, {"at": 30, "add": [[1, 3]]}, {"at": 45, "remove": [[1, 3]]}]


def _same_as_simulate(config, results):
    for trial, result in enumerate(results):
        expected = run_episode(config, trial)
        assert result.outcomes == expected.outcomes
        assert result.rounds == expected.rounds and result.gammas == expected.gammas
        assert (result.dispatches, result.wasted_trips, result.rejected) == (expected.dispatches, expected.wasted_trips, 0)


@pytest.mark.parametrize("policy", ["ibr", "edd"])
def test_run_equals_simulate_package_by_package_across_every_change(tmp_path, policy):
    config = load(policy=policy, schedule=CHANGES, horizon=50, arrivals_until=40, trials=2)
    with Deployment(config, logs=tmp_path) as d:
        results = [m.core() for m in d.results()]
    _same_as_simulate(config, results)
    assert results[0].gammas[6:8] == [1, 5] and results[0].gammas[35] == 2
    for log in d.folder.glob("*.log"):  # nobody rejected anything: every message on its period's keys
        assert "rejected" not in log.read_text(), log


@pytest.fixture(scope="module")
def spied(tmp_path_factory, spy):
    """One paced run (Hungarian: statuses travel too) with a spy logged in as hub 1 that listens to
    everything and puts a forged hub 3 proposal on a period key."""
    tmp = tmp_path_factory.mktemp("schedule")
    config = load(policy="hungarian", schedule=SPY_CHANGES, horizon=60, arrivals_until=50, trials=1)
    with Deployment(config, logs=tmp, realtime=0.03) as d, spy(d, 1, settle=0.3) as (session, heard):
        forged = wire.ProposalMsg(trial=99, t=31, round=1, hub=3, choices=((6, 0),), changed=True, planning_s=0.0)
        session.put(d.keys.proposal_in(3, 2), forged.model_dump_json(),
                    encoding=zenoh.Encoding.APPLICATION_JSON.with_schema("ProposalMsg"))
        results = [m.core() for m in d.results()]
    return {"config": config, "heard": heard, "deployment": d, "results": results}


def test_hub_1_hears_hub_3_only_while_an_edge_allows_it(spied):
    d, comm = spied["deployment"], spied["config"].comm_schedule()
    from_3 = []
    for key, payload in spied["heard"]:
        assert wire.Keys.period_of(key) is not None or "/hub/" not in key
        if "/hub/" in key and key.split("/")[-2] == "3":
            msg = json.loads(payload)
            period = wire.Keys.period_of(key)
            assert (1, 3) in comm.periods[period].graph.edges and comm.period(msg["t"]) == period
            from_3.append(period)
    assert 2 in from_3 and not {1, 3} & set(from_3)
    assert any(wire.Keys.period_of(k) == 1 and k.split("/")[-2] in ("2", "5") for k, _ in spied["heard"])  # the ring's
    _same_as_simulate(spied["config"], spied["results"])


def test_the_recording_follows_the_schedule(spied, tmp_path):
    d, comm = spied["deployment"], spied["config"].comm_schedule()
    rec = read(d.mcap)
    assert [(m.t, m.period, m.gamma) for _, m in rec.of(wire.GraphChangeMsg)] == [
        (p.start, p.index, p.gamma) for p in comm.periods]
    assert not [m for r, m in rec.of(wire.ProposalMsg) if m.trial == 99]  # the forged put reached nobody
    report = audit(rec)
    assert report.ok, [(c.name, c.detail) for c in report.checks if not c.ok] or report.divergence
    assert len(report.checks) == 8
    periods = analyze(rec)["communication"]["by_period"]
    three_to_one = [sum(e["messages"] for e in p["by_edge"] if (e["from"], e["to"]) == ("hub3", "hub1")) for p in periods]
    assert three_to_one[0] > 0 and three_to_one[2] > 0 and three_to_one[1] == three_to_one[3] == 0
    assert [p["gamma"] for p in periods] == [p.gamma for p in comm.periods]
    # every tick committed once: the changes lost none
    commits = [m.t for _, m in rec.of(wire.CommitMsg)]
    assert commits == list(range(60))
    assert draw_timeline(rec, tmp_path).stat().st_size > 0


def test_audit_names_a_graph_announcement_that_does_not_follow_the_schedule(spied):
    rec = read(spied["deployment"].mcap)
    change = next(i for i, m in enumerate(rec.messages) if m.schema == "GraphChangeMsg" and b'"period":2' in m.data)
    bad = rec.messages[change]
    rec.messages[change] = type(bad)(bad.topic, bad.schema, bad.log_time, bad.publish_time,
                                     bad.data.replace(b'"gamma":', b'"gamma":1', 1))
    failed = [c.name for c in audit(rec).checks if not c.ok]
    announced = "every graph period was announced at its first tick with the schedule's edges and gamma"
    # a gamma out of its range may also fail the announcement's own validation (a kind check)
    assert announced in failed and set(failed) <= {announced, "every message travels on a key that carries its kind"}
