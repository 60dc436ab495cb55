"""From a recording to answers: analyze, audit, replay, plots, Foxglove topics, crash recovery."""

import json
import os
import signal
import struct
import subprocess
import sys
import time

import pytest
import zenoh

from agents.registry import load_config as load
from comms.bus import wire
from comms.bus.acl import client_config
from comms.deploy.deployment import Deployment
from comms.recording.read import read
from comms.recording.recorder import Complete, McapSink

pytestmark = pytest.mark.timeout(240)


def mrta(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "comms.cli", *args], capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("rec")
    out = mrta("run", "--trials", "2", "--horizon", "80", "--arrivals-until", "50", "--graph", "ring",
               "--logs", str(tmp), "--json")
    assert out.returncode == 0, out.stderr
    printed = json.loads(out.stdout)
    return printed, tmp


def test_analyze_equals_what_run_printed(run):
    printed, _ = run
    out = mrta("analyze", printed["mcap"], "--json")
    assert out.returncode == 0, out.stderr
    analysed = json.loads(out.stdout)
    for key, value in printed.items():
        if key not in ("wall_time_s", "run", "mcap"):
            assert analysed[key] == value, key
    assert analysed["recording"]["complete"] and analysed["recording"]["unreadable"] == 0
    hubs = analysed["hubs"]
    assert sum(h.get("delivered", 0) for h in hubs.values()) == round(printed["delivered_mean"] * 2)
    edges = {(e["from"], e["to"]) for e in analysed["communication"]["by_edge"]}
    assert ("hub1", "hub2") in edges and ("hub1", "hub3") not in edges  # ring: hub 2 observes 1, hub 3 does not


def test_audit_passes_on_a_real_recording(run):
    out = mrta("audit", run[0]["mcap"])
    assert out.returncode == 0, out.stdout + out.stderr
    assert "audit passed" in out.stdout and "FAIL" not in out.stdout


def test_a_recording_is_complete_once_it_holds_the_results_of_every_trial_of_its_run(run):
    rec = read(run[0]["mcap"])
    (_, info), = rec.of(wire.RunInfo)
    results = [m for _, m in rec.of(wire.ResultsMsg)]
    assert [m.trial for m in results] == [0, 1]
    for order in ([info, *results], [*results, info], [results[1], info, results[0]]):
        complete = Complete()
        for k, msg in enumerate(order):
            complete.saw(msg)
            assert complete.done.is_set() == (k == len(order) - 1)
    complete = Complete()
    for msg in (info, results[1], results[1], *[m for _, m in rec.of(wire.CommitMsg)]):
        complete.saw(msg)
    assert not complete.done.is_set()  # trial 0's results are missing


def _rewrite(src, dst, change):
    """Copy a recording, passing each message through ``change`` (which may alter its payload, or
    leave the message out with None)."""
    rec = read(src)
    sink = McapSink(dst, {"run": "copy"})
    for name, data in rec.metadata.items():
        if name != "mrta.run":
            sink.metadata(name, data)
    for m in rec.messages:
        data = change(m)
        if data is not None:
            sink.write(m.topic, m.schema, data, m.log_time, m.publish_time)
    sink.finish()


def _audit_rewritten(src, dst, change):
    _rewrite(src, dst, change)
    return mrta("audit", str(dst))


def test_audit_names_an_altered_outcome(run, tmp_path):
    altered = {}

    def change(m):
        if not altered and m.schema == "TickReportMsg" and b'"delivered"' in m.data:
            altered["topic"], altered["log_time"] = m.topic, m.log_time
            return m.data.replace(b'"delivered"', b'"found-done"', 1)
        return m.data

    out = _audit_rewritten(run[0]["mcap"], tmp_path / "altered.mcap", change)
    assert out.returncode == 1
    assert f"{altered['topic']} at log time {altered['log_time']}" in out.stdout


def test_audit_names_a_missing_report_that_the_world_could_not_withhold(run, tmp_path):
    """The recording lacks reports the world withheld (hubs at rest, told nothing), and the audit
    passes; without one that brings a package to its hub, it fails and names it."""
    rec = read(run[0]["mcap"])
    config = rec.config()
    reports = [m for _, m in rec.of(wire.TickReportMsg)]
    assert 0 < len(reports) < config.trials * config.horizon * config.depots
    gone = next(m for m in reports if m.new_tasks and m.t > 0)
    topic = wire.Keys(rec.info().run).tick(gone.hub)

    def change(m):
        if m.topic == topic and m.schema == "TickReportMsg":
            msg = wire.TickReportMsg.model_validate_json(m.data)
            if (msg.trial, msg.t) == (gone.trial, gone.t):
                return None
        return m.data

    out = _audit_rewritten(run[0]["mcap"], tmp_path / "missing.mcap", change)
    assert out.returncode == 1
    assert f"no report recorded for hub {gone.hub} at trial {gone.trial}, tick {gone.t}" in out.stdout


def test_replay_delivers_every_message_in_order(run, tmp_path):
    rec = read(run[0]["mcap"])
    router = subprocess.Popen([sys.executable, "-m", "comms.cli", "router"], stdout=subprocess.PIPE, text=True)
    try:
        locator = router.stdout.readline().split()[-1]
        got = []
        with zenoh.open(zenoh.Config.from_json5(json.dumps(client_config([locator])))) as s:
            sub = s.declare_subscriber("mrta/**", lambda x: got.append((str(x.key_expr), x.payload.to_bytes())))
            time.sleep(0.3)
            out = mrta("replay", run[0]["mcap"], "--connect", locator, "--speed", "0")
            assert out.returncode == 0, out.stderr
            deadline = time.monotonic() + 10
            while len(got) < len(rec.messages) and time.monotonic() < deadline:
                time.sleep(0.05)
            sub.undeclare()
        expected = [(m.topic, m.data) for m in sorted(rec.messages, key=lambda m: m.log_time)]
        assert got == expected
    finally:
        router.send_signal(signal.SIGTERM)
        router.wait(10)


def test_a_file_cut_short_is_recovered_up_to_the_cut(run, tmp_path):
    data = open(run[0]["mcap"], "rb").read()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    full = read(run[0]["mcap"])
    out = mrta("analyze", str(cut), "--json")
    assert out.returncode == 0, out.stderr
    rec = json.loads(out.stdout)["recording"]
    assert not rec["complete"] and rec["unreadable"] >= 1
    assert 0 < rec["messages"] < len(full.messages)
    text = mrta("analyze", str(cut)).stdout
    assert "recording incomplete" in text and f"recovered {rec['messages']} messages" in text


def test_a_recorder_killed_with_sigkill_leaves_a_readable_file(tmp_path):
    config = load(horizon=150, arrivals_until=100)
    with Deployment(config, logs=tmp_path, realtime=0.02) as d:
        def kill_at_tick_20(trial, t):  # by the run's progress, not by the clock: a loaded machine starts late
            if t == 20:
                os.kill(d.processes["recorder"].popen.pid, signal.SIGKILL)
        d.results(kill_at_tick_20)
    rec = read(d.mcap)
    assert not rec.complete
    assert len(rec.messages) > 50 and rec.info() is not None
    out = json.loads(mrta("analyze", str(d.mcap), "--json").stdout)
    assert out["recording"]["messages"] == len(rec.messages) and out["trials_recorded"] == 0


def _png_size(path):
    head = open(path, "rb").read(24)
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", head[16:24])


def test_plots_are_nonempty_images_of_the_expected_size(run, tmp_path):
    out = mrta("plot", run[0]["mcap"], "--out", str(tmp_path))
    assert out.returncode == 0, out.stderr
    map_png, timeline_png = out.stdout.split()
    w, h = _png_size(map_png)
    assert 500 <= w <= 1000 and 500 <= h <= 1000
    w, h = _png_size(timeline_png)
    assert 800 <= w <= 1100 and 300 <= h <= 500
    assert os.path.getsize(map_png) > 20_000 and os.path.getsize(timeline_png) > 10_000


def test_recording_carries_foxglove_map_topics(run):
    rec = read(run[0]["mcap"])
    maps = [m for m in rec.messages if m.schema == "foxglove.GeoJSON"]
    hubs = [m for m in maps if m.topic.endswith("/viz/hubs")]
    ticks = [m for m in maps if m.topic.endswith("/viz/map")]
    assert len(hubs) == 1 and len(ticks) == 2 * 80
    doc = json.loads(wire.GeoJSON.model_validate_json(hubs[0].data).geojson)
    assert doc["type"] == "FeatureCollection" and sum(f["geometry"]["type"] == "Polygon" for f in doc["features"]) == 5
    tick = json.loads(wire.GeoJSON.model_validate_json(ticks[40].data).geojson)
    drones = [f for f in tick["features"] if f["properties"]["name"].startswith("drone")]
    assert len(drones) == 15
    for f in drones:
        lon, lat = f["geometry"]["coordinates"]
        assert 37.6 < lat < 37.9 and -122.6 < lon < -122.3


def test_the_recorded_map_of_every_tick_is_the_worlds(run):
    """Built in a process of its own from the world's changes, each trial's maps are recorded in tick
    order, one per tick, each the text of the whole map of the in-process world at that tick."""
    from comms.local import Episode
    from world.clock import run_world
    from world.viz import map_geojson

    rec = read(run[0]["mcap"])
    config = rec.config()
    texts = [wire.GeoJSON.model_validate_json(m.data).geojson for m in rec.messages if m.topic.endswith("/viz/map")]
    expected = []

    def whole_map(t, world):
        expected.append(json.dumps(map_geojson(t, world.drone_positions(float(t)), world.hub_of,
                                               world.package_states(t))))

    for trial in range(config.trials):
        episode = Episode.build(config, trial)
        run_world(episode.world, episode.transport(), config.horizon, episode.policy.max_rounds,
                  on_tick=lambda t, world=episode.world: whole_map(t, world))
    assert len(texts) == len(expected) == config.trials * config.horizon
    assert texts == expected


def test_live_bridge_forwards_to_a_foxglove_sink(run, tmp_path):
    import foxglove

    from comms.bus.live import MapBridge

    rec = read(run[0]["mcap"])
    keys = wire.Keys(rec.info().run)
    path = tmp_path / "live.mcap"
    with foxglove.open_mcap(str(path)):
        bridge = MapBridge(keys)
        for m, msg in rec.of(wire.GeoJSON):
            bridge.handle(m.topic, msg)
    forwarded = read(path)
    topics = {m.topic for m in forwarded.messages}
    assert topics == {"/map/hubs", "/map/run"}
    assert sum(m.topic == "/map/run" for m in forwarded.messages) == 160


def test_run_live_serves_a_foxglove_websocket_during_the_run(tmp_path):
    import socket

    proc = subprocess.Popen([sys.executable, "-m", "comms.cli", "run", "--live", "--live-port", "0", "--realtime",
                             "0.02", "--horizon", "150", "--logs", str(tmp_path)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = ""
        deadline = time.monotonic() + 60
        while "ws://" not in line and time.monotonic() < deadline:
            line = proc.stderr.readline()
        port = int(line.split("ws://127.0.0.1:")[1].split()[0])
        with socket.create_connection(("127.0.0.1", port), timeout=5) as s:
            s.sendall(b"GET / HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                      b"Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n"
                      b"Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n")
            assert s.recv(200).startswith(b"HTTP/1.1 101")
        assert proc.wait(120) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
