"""Fault injection on real processes: dead, stalled and restarted hubs, a restarted router and
recorder, slow and cut links, and hostile input. After every fault run: every package ends exactly
once, no drone flies two packages at once, every process exits, the recording reads back."""

import json
import random
import re
import threading

import pytest
import zenoh

from agents.registry import load_config as load
from comms.bus import wire
from comms.bus.acl import client_config, hub_role, read_credentials
from comms.deploy.deployment import Deployment
from comms.faults.plan import FaultPlan, load_plan
from comms.local import run_episode
from comms.recording.read import read
from world.config import ConfigError

pytestmark = [pytest.mark.faults, pytest.mark.timeout(240)]
HORIZON = 100


def _plan(*faults):
    return FaultPlan.model_validate({"faults": [dict(f) for f in faults]})


def _invariants(config, result, deployment):
    ids = [o.task for o in result.outcomes]
    assert sorted(ids) == list(range(result.packages))  # every package ends exactly once
    delivered = [o.task for o in result.outcomes if o.delivered]
    assert len(delivered) == len(set(delivered)) == result.delivered  # no delivery counted twice
    assert result.rejected == 0  # no drone dispatched while away (the world refuses it otherwise)
    for path in deployment.segments:
        assert read(path).messages  # every segment reads back


def _run(tmp_path, plan=None, realtime=0.04, **settings):
    config = load(horizon=HORIZON, arrivals_until=70, **settings)
    with Deployment(config, logs=tmp_path, realtime=realtime, round_timeout=3.0, faults=plan) as d:
        result = d.results()[0].core()
    assert all(p.popen.poll() is not None for p in d.processes.values())  # every process exited
    _invariants(config, result, d)
    return config, result, d


def _world_log(d):
    return (d.folder / "world.log").read_text()


def test_plan_validation(tmp_path):
    with pytest.raises(ValueError, match="needs 'hub'"):
        _plan({"kind": "kill-hub", "at": 3})
    with pytest.raises(ValueError, match="until"):
        _plan({"kind": "stall-hub", "hub": 1, "at": 3})
    f = tmp_path / "p.toml"
    f.write_text('[[faults]]\nkind = "kill-hub"\nhub = 3\nat = 20\nuntil = 10\n')
    with pytest.raises(ConfigError, match="until"):
        load_plan(f)
    f.write_text('[[faults]]\nkind = "melt-hub"\nhub = 3\nat = 20\n')
    with pytest.raises(ConfigError, match="kind"):
        load_plan(f)


def test_a_killed_hub_lets_the_others_carry_on_and_its_drones_in_flight_land(tmp_path):
    config, result, d = _run(tmp_path, _plan({"kind": "kill-hub", "hub": 3, "at": 20}))
    # the kill lands as tick 20 begins; on a loaded machine the world may notice a tick or two later
    assert re.search(r"hub\(s\) \[3\] gone at tick 2[0-2]", _world_log(d))
    rec = read(d.mcap)
    commits = {m.t: m for _, m in rec.of(wire.CommitMsg)}
    assert sorted(commits) == list(range(HORIZON))  # no tick lost
    assert all(3 in commits[t].absent for t in range(23, HORIZON))
    hub3 = {d_ for d_ in range(config.drones) if d_ // 3 == 2}
    flown_before = {(drone, task) for _, p in rec.of(wire.ProposalMsg) if p.hub == 3 and p.t < 23
                    for drone, task in p.choices}
    landed_after = [o for o in result.outcomes if o.delivered and o.drone in hub3 and o.time > 20]
    assert landed_after and all((o.drone, o.task) in flown_before for o in landed_after)
    assert not any(p.hub == 3 and p.t > 22 for _, p in rec.of(wire.ProposalMsg))
    baseline = run_episode(config, 0)
    print(f"kill hub 3 at 20: frac late {result.frac_late:.3f} vs fault-free {baseline.frac_late:.3f}")


def test_a_restarted_hub_rebuilds_from_what_it_may_hear_and_takes_part_again(tmp_path):
    config, result, d = _run(tmp_path, _plan({"kind": "kill-hub", "hub": 3, "at": 20, "until": 35}))
    log = _world_log(d)
    assert re.search(r"\[3\] gone at tick 2[0-2]", log) and "hub 3 is back" in log
    rec = read(d.mcap)
    back = int(log.split("hub 3 is back at tick ")[1].split(":")[0])
    resync = [m for _, m in rec.of(wire.TickReportMsg) if m.hub == 3 and m.t == back]
    assert resync and resync[0].new_tasks  # what it senses now, all at once
    assert any(p.hub == 3 and p.t >= back and p.choices for _, p in rec.of(wire.ProposalMsg))
    # a freshly started process can be slow on its first ticks and be left out once more as silent;
    # it must be back for good soon after
    assert not [m for _, m in rec.of(wire.CommitMsg) if 3 in m.absent and m.t > back + 10]


def test_a_stalled_hub_is_waited_for_then_left_out_then_back(tmp_path):
    config, result, d = _run(tmp_path, _plan({"kind": "stall-hub", "hub": 2, "at": 15, "until": 60}))
    log = _world_log(d)
    assert "hub(s) [2] silent" in log
    rec = read(d.mcap)
    assert any(p.hub == 2 and p.t > 60 for _, p in rec.of(wire.ProposalMsg))


def test_a_router_restart_loses_no_tick_and_applies_nothing_twice(tmp_path):
    config, result, d = _run(tmp_path, _plan({"kind": "restart-router", "at": 50}), realtime=None)
    expected = run_episode(config, 0)
    assert result.outcomes == expected.outcomes  # the same run as without the restart
    assert result.dispatches == expected.dispatches


def test_a_delayed_link_slows_the_run_but_changes_no_decision(tmp_path):
    config, result, d = _run(tmp_path, _plan({"kind": "delay-link", "hub": 2, "at": 0, "until": 60,
                                              "delay_ms": 200.0}), realtime=None)
    expected = run_episode(config, 0)
    assert result.outcomes == expected.outcomes  # hub 2's decisions applied at the right ticks
    assert d.proxies[2].bytes_forwarded > 0


def test_a_cut_link_is_a_dead_hub_until_restored(tmp_path):
    config, result, d = _run(tmp_path, _plan({"kind": "cut-link", "hub": 4, "at": 20, "until": 40}))
    log = _world_log(d)
    assert "[4]" in log  # noticed (gone or silent)
    rec = read(d.mcap)
    assert any(p.hub == 4 and p.t > 45 for _, p in rec.of(wire.ProposalMsg))


def test_a_restarted_recorder_continues_in_a_linked_segment_and_states_the_gap(tmp_path):
    config, result, d = _run(tmp_path, _plan({"kind": "restart-recorder", "at": 30, "until": 40}))
    assert len(d.segments) == 2
    first, second = read(d.segments[0]), read(d.segments[1])
    assert not first.complete and first.messages  # killed: recovered up to the kill
    meta = second.metadata["mrta.segment"]
    assert meta["previous"] == d.segments[0].name and "not recorded" in meta["gap"]
    assert second.of(wire.ResultsMsg)  # the results of the run are in the last segment


def test_hostile_input_is_rejected_counted_and_changes_nothing(tmp_path):
    """10,000 malformed messages from hub 1's credentials while a run goes on."""
    config = load(horizon=HORIZON, arrivals_until=70)
    rng = random.Random(1)
    with Deployment(config, logs=tmp_path, realtime=0.03, round_timeout=3.0) as d:
        keys = d.keys
        creds = read_credentials(d.credentials[hub_role(1)])
        s = zenoh.open(zenoh.Config.from_json5(json.dumps(client_config([d.locator], creds))))
        running = threading.Event()
        sent = []
        fuzzer = threading.Thread(target=lambda: (running.wait(30), sent.append(_fuzz(s, keys, rng))))
        fuzzer.start()
        try:
            result = d.results(lambda trial, t: t >= 5 and running.set())[0].core()
        finally:
            fuzzer.join(60)
            s.close()
    assert sent == [10_000]
    expected = run_episode(config, 0)
    assert result.outcomes == expected.outcomes
    log = _world_log(d)
    rejected = int(re.search(r"world: rejected (\d+) message\(s\)", log).group(1))
    assert rejected >= 5000
    hub2 = (d.folder / "hub2.log").read_text()
    assert "rejected" in hub2


def _fuzz(s, keys, rng) -> int:
    """Malformed messages of every kind, on the keys hub 1 may publish on; returns how many."""
    enc = zenoh.Encoding.APPLICATION_JSON
    valid = wire.ProposalMsg(trial=0, t=1, round=1, hub=1, choices=((0, 1),), changed=True, planning_s=0.0)
    for i in range(10_000):
        kind = i % 8
        if kind == 0:
            payload, e = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 64))), enc.with_schema("ProposalMsg")
        elif kind == 1:
            payload, e = b'{"trial": 0, "t": "x"}', enc.with_schema("ProposalMsg")
        elif kind == 2:
            payload, e = valid.model_dump_json().replace('"changed":true', '"changed":true,"x":1').encode(), enc.with_schema("ProposalMsg")
        elif kind == 3 and i < 200:  # a few oversized ones: 1,250 would be 1.3 GB to route to every receiver,
            # more than a loaded machine delivers before the run ends (what arrives would depend on the load)
            payload, e = b"{" + b" " * (wire.MAX_PAYLOAD + 10) + b"}", enc.with_schema("ProposalMsg")
        elif kind == 3:
            payload, e = b"{" + b" " * 1000, enc.with_schema("ProposalMsg")
        elif kind == 4:  # another hub's drones
            payload, e = valid.model_copy(update={"choices": ((7, 1),), "t": 10**6}).model_dump_json().encode(), enc.with_schema("ProposalMsg")
        elif kind == 5:  # a past tick (a replay)
            payload, e = valid.model_copy(update={"t": 0, "round": 1}).model_dump_json().encode(), enc.with_schema("ProposalMsg")
        elif kind == 6:  # a hub that does not exist
            payload, e = valid.model_copy(update={"hub": 99}).model_dump_json().encode(), enc.with_schema("ProposalMsg")
        else:  # a far future tick, wrong schema
            payload, e = valid.model_copy(update={"t": 10**6}).model_dump_json().encode(), enc.with_schema("HubStatusMsg")
        s.put(keys.proposal(1) if kind != 3 else keys.status(1), payload, encoding=e,
              congestion_control=zenoh.CongestionControl.BLOCK)
    return 10_000
