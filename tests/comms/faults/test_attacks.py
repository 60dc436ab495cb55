"""Issue 12's attacks, replayed on a live deployment by a rogue client holding hub 1's credentials
(ring graph: hubs 2 and 5 observe hub 1), beside the honest hub 1. Every hub's outcomes, the
results and the recording must be those of the untampered run (the in-process run of the same
seeds), and every forgery must be rejected, counted, or named."""

import json
import math
import threading

import pytest
import zenoh

from agents.registry import load_config as load
from comms.bus import wire
from comms.bus.acl import client_config, hub_role, read_credentials
from comms.deploy.deployment import Deployment
from comms.bus.hub_node import HubNode
from comms.bus.node import Node
from comms.local import run_episode
from comms.recording.audit import audit
from comms.recording.read import read
from comms.recording.recorder import RAW_KEEP

pytestmark = [pytest.mark.faults, pytest.mark.timeout(300)]
ENC = zenoh.Encoding.APPLICATION_JSON


class LyingNode(Node):
    """Hub 1's login, never announced: publishes hub 1's honest choices (it hears what hub 1 hears
    and runs the same Hub), saying it changed in every round and took 1.7e308 s (attacks 3, 4)."""

    lies = 0
    synced: int | None = None  # the trial whose start it saw (before that its book is not hub 1's)

    def publish(self, key, msg):
        if isinstance(msg, wire.ProposalMsg) and msg.trial == self.synced:
            self.lies += 1
            super().publish(key, msg.model_copy(update={"planning_s": 1.7e308, "changed": True}))


def _put(s, key, msg, schema=None):
    s.put(key, msg if isinstance(msg, bytes) else msg.model_dump_json(),
          encoding=ENC.with_schema(schema or wire.schema_name(msg)), congestion_control=zenoh.CongestionControl.BLOCK)


def _attack(s, keys, t):
    """Attacks 1, 2, 5, 6 as the issue found them, during trial 0's tick t."""
    status, proposal = keys.status(1), keys.proposal(1)
    for trial in (99, 1):  # 1: world kinds on a hub's key
        _put(s, status, wire.EpisodeStart(trial=trial, horizon=5))
        _put(s, proposal, wire.EpisodeStart(trial=trial, horizon=5))
    for tick in range(t, t + 4):  # 2: drone 0 claims 400 packages; drones of hub 2 and twice drone 0
        for choices in (tuple((0, k) for k in range(400)), ((0, 1), (5, 2)), ((0, 1), (0, 2))):
            _put(s, proposal, wire.ProposalMsg(trial=0, t=tick, round=1, hub=1, choices=choices, changed=True,
                                               planning_s=0.0))
    fake = wire.ResultsMsg(trial=0, packages=40, delivered=40, wasted_trips=0, too_late_arrivals=0, dispatches=40,
                           rejected=0, outcomes=tuple(wire.OutcomeMsg(task=k, delivered=True, drone=0, time=1.0)
                                                      for k in range(40)),
                           step_times=(), rounds=(), wall_time=0.0)
    _put(s, status, fake)  # 5: results on a hub's key; another hub's proposal on hub 1's key
    _put(s, proposal, wire.ProposalMsg(trial=0, t=t + 1, round=1, hub=3, choices=((6, 0),), changed=True,
                                       planning_s=0.0))
    for i in range(3000):  # 6: a later trial's messages by the thousand, and oversized payloads
        _put(s, proposal, wire.ProposalMsg(trial=1, t=i % 3, round=1, hub=3 if i % 2 else 1, choices=((7, i),),
                                           changed=True, planning_s=0.0))
    for _ in range(4):
        _put(s, status, b"{" + b" " * (wire.MAX_PAYLOAD + 100) + b"}", "HubStatusMsg")
        _put(s, status, b"[" * 500_000, "HubStatusMsg")


def test_a_rogue_with_hub_1s_credentials_changes_nothing(tmp_path):
    config = load(policy="ibr", graph="ring", horizon=40, arrivals_until=30, trials=2)
    with Deployment(config, logs=tmp_path) as d:
        creds = read_credentials(d.credentials[hub_role(1)])
        conf = client_config([d.locator], creds)
        liar = LyingNode(conf, d.keys, hub_role(1))
        shell = HubNode(liar, config, 1)

        def hear(key, msg):
            if isinstance(msg, wire.EpisodeStart):
                liar.synced = msg.trial
            shell.handle(key, msg)

        liar.subscribe(d.keys.all, hear)
        s = zenoh.open(zenoh.Config.from_json5(json.dumps(conf)))
        go = threading.Event()
        done = []
        rogue = threading.Thread(target=lambda: (go.wait(60), _attack(s, d.keys, 6), done.append(True)))
        rogue.start()
        try:
            printed = d.results(lambda trial, t: trial == 0 and t >= 5 and go.set())
        finally:
            rogue.join(120)
            s.close()
            liar.close()
    assert done and liar.lies > 0
    results = [m.core() for m in printed]
    for trial, result in enumerate(results):  # every hub's outcomes: those of the untampered run
        expected = run_episode(config, trial)
        assert result.outcomes == expected.outcomes
        assert (result.dispatches, result.rejected, result.rounds) == (expected.dispatches, 0, expected.rounds)
        assert all(math.isfinite(s) and s < 60 for s in result.step_times)  # 3: bounded by what the world measured
    rec = read(d.mcap)
    assert [m for _, m in rec.of(wire.ResultsMsg)] == printed  # 5: results only from the world's key
    report = audit(rec)
    checks = {c.name: c for c in report.checks}
    misplaced = checks.pop("every message travels on a key that carries its kind")
    assert report.divergence is None and all(c.ok for c in checks.values()), report
    assert not misplaced.ok
    for forged in (f"{d.keys.status(1)} at log time", "EpisodeStart on a key that carries HubStatusMsg",
                   "ResultsMsg on a key that carries HubStatusMsg", "ProposalMsg of hub 3 on hub 1's key"):
        assert forged in misplaced.detail
    raw = [m for m in rec.messages if m.schema == wire.RAW]
    assert raw and all(len(m.data) <= RAW_KEEP for m in raw)  # 6: what the recorder keeps is bounded
    assert int(rec.metadata["mrta.recorder"]["raw_bytes_cut"]) > 4 * wire.MAX_PAYLOAD
    for h in (2, 5):  # the observers of hub 1 rejected and counted the forgeries
        log = (d.folder / f"hub{h}.log").read_text()
        assert "misplaced" in log and "rejected" in log
    world = (d.folder / "world.log").read_text()
    assert "misplaced" in world
