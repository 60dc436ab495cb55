"""The multi-process deployment on a real Zenoh router (loopback, free port, scouting off): the same
results as in-process, ACLs enforced by the router, and a complete MCAP record.

Every test bounds its time, and the Deployment context stops every process even when a test fails."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import zenoh
from mcap.reader import make_reader

from agents.registry import load_config as load
from comms.bus import wire
from comms.bus.acl import client_config, hub_role, read_credentials
from comms.deploy.deployment import Deployment
from comms.local import run_episode

pytestmark = pytest.mark.timeout(180)
SHORT = dict(horizon=60, arrivals_until=40, trials=2)


def _deployed(tmp_path, **settings):
    config = load(**settings)
    with Deployment(config, logs=tmp_path) as d:
        return config, [m.core() for m in d.results()], d


@pytest.mark.parametrize("policy,graph", [
    ("ibr", "complete"), ("ibr", "ring"), ("ibr", "empty"),
    ("edd", "complete"), ("edd", "ring"), ("edd", "empty"),
    ("hungarian", "complete"), ("hungarian", "ring"), ("hungarian", "empty"),
    ("scoba", "complete"),
])
def test_run_equals_simulate_package_by_package(tmp_path, policy, graph):
    config, results, _ = _deployed(tmp_path, policy=policy, graph=graph, **SHORT)
    for trial, result in enumerate(results):
        expected = run_episode(config, trial)
        assert result.outcomes == expected.outcomes
        assert (result.dispatches, result.wasted_trips, result.rejected) == (
            expected.dispatches, expected.wasted_trips, 0)
        assert result.rounds == expected.rounds


@pytest.fixture(scope="module")
def recorded(tmp_path_factory, spy):
    """One paced run (ring graph) with a spy logged in as hub 1 that listens to everything and tries
    to put on hub 3's key; returns what the spy heard and the deployment."""
    tmp = tmp_path_factory.mktemp("acl")
    config = load(graph="ring", horizon=80, arrivals_until=60, trials=1)
    with Deployment(config, logs=tmp, realtime=0.02) as d, spy(d, 1, settle=0.5) as (session, heard):
        forged = wire.ProposalMsg(trial=99, t=1, round=1, hub=3, choices=((6, 0),), changed=True, planning_s=0.0)
        own = wire.HubStatusMsg(trial=99, t=1, hub=1, idle=())
        enc = zenoh.Encoding.APPLICATION_JSON
        session.put(d.keys.proposal(3), forged.model_dump_json(), encoding=enc.with_schema("ProposalMsg"))
        session.put(d.keys.status(1), own.model_dump_json(), encoding=enc.with_schema("HubStatusMsg"))
        results = d.results()
        locator = d.locator
    return {"config": config, "heard": heard, "deployment": d, "results": results, "locator": locator}


def test_a_hub_hears_only_what_its_acl_allows(recorded):
    d = recorded["deployment"]
    keys = [k for k, _ in recorded["heard"]]
    assert keys, "the spy heard nothing at all"
    # ring over 5 hubs: hub 1 observes 2 and 5
    # no commit: a hub reads it in its next report
    allowed = {d.keys.start, d.keys.round, d.keys.tick(1)} | {
        f(g) for g in (2, 5) for f in (d.keys.status, d.keys.proposal)}
    assert set(keys) <= allowed
    assert any(k == d.keys.proposal(2) for k in keys) and any(k == d.keys.tick(1) for k in keys)
    for k in keys:
        assert "/hub/3/" not in k and "/hub/4/" not in k and "/tick/2" not in k


def test_only_tasks_in_the_hubs_region_reach_it(recorded):
    from agents.setup import scenario
    sc = scenario(recorded["config"])
    for key, payload in recorded["heard"]:
        if key.endswith("/tick/1"):
            msg = wire.TickReportMsg.model_validate_json(payload)
            for k in msg.new_tasks:
                _, visible = sc.mean_travel([k.lat], [k.lon])
                assert visible[0, 0]


def _mcap_messages(path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        return [(schema, channel, message) for schema, channel, message in reader.iter_messages()]


def test_a_forged_put_reaches_nobody_not_even_the_recorder(recorded):
    d = recorded["deployment"]
    msgs = _mcap_messages(d.mcap)
    forged = [m for _, c, m in msgs if c.topic == d.keys.proposal(3) and b'"trial":99' in m.data]
    own = [m for _, c, m in msgs if c.topic == d.keys.status(1) and b'"trial":99' in m.data]
    assert forged == []
    assert len(own) == 1  # the same spy's put on its own key is recorded: the check can see puts


def test_unauthenticated_and_wrong_password_are_refused(recorded, tmp_path):
    config = load(horizon=5, arrivals_until=0, trials=1)
    with Deployment(config, logs=tmp_path) as d:
        user, _ = read_credentials(d.credentials[hub_role(2)])
        for creds in (None, (user, "wrong-password"), ("intruder", "x")):
            with pytest.raises(zenoh.ZError):
                zenoh.open(zenoh.Config.from_json5(json.dumps(client_config([d.locator], creds))))
        d.results()


def test_mcap_holds_every_kind_with_its_schema_and_the_results(recorded):
    d = recorded["deployment"]
    msgs = _mcap_messages(d.mcap)
    kinds = {s.name for s, _, _ in msgs if s is not None}
    assert {"EpisodeStart", "TickReportMsg", "HubStatusMsg", "ProposalMsg", "CommitMsg", "ResultsMsg"} <= kinds
    for schema, channel, _ in msgs:
        if schema is not None:
            assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
            assert json.loads(schema.data)["title"] == schema.name
    printed = recorded["results"][0]
    recorded_results = [wire.ResultsMsg.model_validate_json(m.data) for s, c, m in msgs if c.topic == d.keys.results]
    assert recorded_results == [printed]
    # recomputed from the record: every delivered package was dispatched in a recorded proposal, and
    # every one completed before the last tick was reported to its hub as delivered
    dispatched = set()
    for s, c, m in msgs:
        if s is not None and s.name == "ProposalMsg":
            p = wire.ProposalMsg.model_validate_json(m.data)
            if p.trial == 0:
                dispatched |= {(drone, task) for drone, task in p.choices}
    delivered = [o for o in printed.outcomes if o.delivered]
    assert len(delivered) == printed.delivered
    assert all((o.drone, o.task) in dispatched for o in delivered)
    reported = {(a.drone, a.task) for s, c, m in msgs if s is not None and s.name == "TickReportMsg"
                for a in wire.TickReportMsg.model_validate_json(m.data).arrivals if a.outcome == "delivered"}
    horizon = recorded["config"].horizon
    early = {(o.drone, o.task) for o in delivered if o.time <= horizon - 1}
    assert early and early <= reported


def test_a_hub_that_cannot_plan_takes_no_turn_and_its_observers_are_told(recorded):
    """In the recording: no proposal of a hub at a tick whose report names it quiet (it cannot plan),
    every report names exactly the quiet hubs among its hub and those it observes, and the reports
    missing are exactly those the world withholds (a hub resting, told nothing: its report then is
    its last one's idle drones and nothing else, as far as the rule can tell)."""
    from comms.recording.read import read
    from world.messages import TickReport
    from world.quiet import Quiet

    rec = read(recorded["deployment"].mcap)
    reports: dict[tuple[int, int], dict[int, wire.TickReportMsg]] = {}
    for _, m in rec.of(wire.TickReportMsg):
        reports.setdefault((m.trial, m.t), {}).setdefault(m.hub, m)
    quiet = {(trial, t, h) for (trial, t), of in reports.items() for h, m in of.items()
             if h in m.quiet and h not in m.absent}
    proposed = {(m.trial, m.t, m.hub) for _, m in rec.of(wire.ProposalMsg)}
    assert quiet and proposed and not quiet & proposed
    config = recorded["config"]
    hubs = list(range(1, config.depots + 1))
    world, idle, trial, missing = None, {}, None, 0
    for (trial_now, t), of in sorted(reports.items()):
        if trial_now != trial:
            world, idle, trial = Quiet(config.comm_schedule(), hubs, withhold=True), {}, trial_now
        idle.update((h, m.idle) for h, m in of.items())
        sent = [of[h].core() if h in of else TickReport(t, h, (), (), idle[h]) for h in hubs]
        assert world.withheld(sent, absent=()) == set(hubs) - set(of)
        missing += len(hubs) - len(of)
        _, told = world.tick(sent)
        assert {h: m.quiet for h, m in of.items()} == {h: told.get(h, ()) for h in of}
    assert missing > 0


def test_ctrl_c_stops_every_process(tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "comms.cli", "run", "--realtime", "0.05", "--logs", str(tmp_path)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while not list(tmp_path.glob("*/world.log")) and time.monotonic() < deadline:
            time.sleep(0.1)
        time.sleep(2.0)
        assert len(_writing_logs_of(next(tmp_path.glob("*/")))) >= 7  # the check sees the roles: router, world, ...
        proc.send_signal(signal.SIGINT)
        proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
    run_dir = next(tmp_path.glob("*/"))
    leftover = subprocess.run(["pgrep", "-f", run_dir.name], capture_output=True, text=True).stdout.split()
    assert leftover == [] and proc.returncode != 0
    assert _writing_logs_of(run_dir) == []  # a role forked from the role server has no run id in its command
    mcap = tmp_path / f"{run_dir.name}.mcap"
    with open(mcap, "rb") as f:  # the recorder finished its file (how much it holds depends on the load)
        assert make_reader(f).get_summary() is not None


def test_a_run_whose_world_ends_badly_after_its_results_fails(tmp_path, monkeypatch, capsys):
    """The results are printed, and so is the world's end (its status, its log), with status 1."""
    from comms import cli

    heard = Deployment.results

    def then_killed(self, *args):
        results = heard(self, *args)
        self.processes["world"].popen.kill()
        return results

    monkeypatch.setattr(Deployment, "results", then_killed)
    code = cli.main(["run", "--horizon", "20", "--arrivals-until", "10", "--json", "--logs", str(tmp_path)])
    out = capsys.readouterr()
    assert code == 1 and json.loads(out.out)["trials"] == 1
    assert f"the world exited with status {-signal.SIGKILL} after its results" in out.err


def _writing_logs_of(run_dir):
    """The processes whose stderr is one of the run's logs (every role's is)."""
    pids = []
    for fd in Path("/proc").glob("[0-9]*/fd/2"):
        try:
            if Path(os.readlink(fd)).parent == run_dir:
                pids.append(fd.parts[2])
        except OSError:  # gone meanwhile, or not ours to read
            pass
    return pids


def test_a_map_builder_that_dies_stops_the_maps_not_the_run(tmp_path):
    """The world's map builder (a process of the world's) killed during a paced run: the maps stop,
    the world says so in its log, and the trial ends with the in-process outcomes."""
    from comms.recording.read import read

    config = load(horizon=60, arrivals_until=40, trials=1)
    with Deployment(config, logs=tmp_path, realtime=0.02) as d:
        world = d.processes["world"]
        children = Path(f"/proc/{world.popen.pid}/task/{world.popen.pid}/children")
        deadline = time.monotonic() + 30
        while not (builder := children.read_text().split()) and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.3)  # a few ticks' maps first
        os.kill(int(builder[0]), signal.SIGKILL)
        results = [m.core() for m in d.results()]
    assert results[0].outcomes == run_episode(config, 0).outcomes
    maps = [m for m in read(d.mcap).messages if m.topic.endswith("/viz/map")]
    assert 0 < len(maps) < config.horizon
    assert "the map builder ended: no more maps" in Path(world.log).read_text()
