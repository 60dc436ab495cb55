"""Hostile local input to every command, generated: configurations, graph files, fault plans, sweep
files and damaged recordings. Every call must end with exit status 2 and one line on stderr (or,
where the README says it recovers, 0/1 with its output), never a traceback, never a hang.

Commands are called in this process (``comms.cli.main``), so that a few hundred inputs take seconds;
the recording they damage is made here too, by the in-process transport writing the messages a
deployment's roles write."""

import random
import signal
import time

import pytest

from agents.registry import load_config as load
from comms import cli
from comms.bus import wire
from comms.local import Episode, HubsInProcess
from comms.recording.recorder import McapSink
from world.config import ConfigError

pytestmark = pytest.mark.timeout(120)
DEAD = "tcp/127.0.0.1:1"  # loopback, nothing listens: a connection is refused at once


class Recording(HubsInProcess):
    """The in-process transport, writing each message under its key as the roles publish it."""

    def __init__(self, episode, sink, keys, trial):
        super().__init__(episode.graph, episode.hubs(), episode.schedule)
        self.sink, self.keys, self.trial, self.previous, self.now = sink, keys, trial, None, 1_000_000_000

    def write(self, key, msg):
        self.now += 1000
        self.sink.write(key, wire.schema_name(msg), msg.model_dump_json().encode(), self.now, self.now)

    def send_reports(self, reports):
        for r in reports:
            self.write(self.keys.tick(r.hub), wire.TickReportMsg.of(self.trial, r, previous=self.previous))
        super().send_reports(reports)

    def proposals(self, t, r):
        heard = super().proposals(t, r)
        for p in heard.values():
            self.write(self.keys.proposal(p.hub), wire.ProposalMsg.of(self.trial, p))
        return heard

    def commit(self, commit):
        self.previous = wire.CommitMsg(trial=self.trial, t=commit.t, rounds=commit.rounds)
        self.write(self.keys.commit, self.previous)
        super().commit(commit)


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    from agents import setup

    config = load(graph="ring", horizon=30, arrivals_until=20, trials=2)
    path = tmp_path_factory.mktemp("fuzz") / "run.mcap"
    keys = wire.Keys("fuzz")
    sink = McapSink(path, {"run": "fuzz"})
    sc = setup.scenario(config)
    info = wire.RunInfo(run="fuzz", config=config.model_dump_json(), hubs=tuple(map(tuple, sc.hubs.tolist())),
                        edges=tuple(sorted(config.comm_graph().edges)))
    sink.write(keys.info, "RunInfo", info.model_dump_json().encode(), 1, 1)
    for trial in range(config.trials):
        transport = Recording(Episode.build(config, trial), sink, keys, trial)
        transport.write(keys.start, wire.EpisodeStart(trial=trial, horizon=config.horizon))
        result = Episode.build(config, trial).run(transport)
        transport.write(keys.results, wire.ResultsMsg.of(trial, result))
    sink.finish()
    return path


def call(capsys, argv):
    """(exit status, stdout, stderr) of one in-process command; a traceback fails the test."""
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    started = time.monotonic()
    try:
        code = cli.main(argv)
    except SystemExit as e:  # argparse
        code = e.code
    finally:
        for s, h in handlers.items():
            signal.signal(s, h)
    out = capsys.readouterr()
    return code, out.out, out.err, time.monotonic() - started


def test_the_synthetic_recording_is_a_sound_one(capsys, recording):
    code, out, err, _ = call(capsys, ["audit", str(recording)])
    assert code == 0 and "audit passed" in out, out + err


def _configs(rng, d):
    """Configuration files, each wrong in at least one way."""
    texts = [
        b"\xff\xfe\x00drones = 3\n", b"drones = [" * 3000 + b"]" * 3000, b"x = " + b"{a=" * 2000 + b"1" + b"}" * 2000,
        b"drones = 'many'\n", b"drones = -1\n", b"window = 1e308\n", b"window = nan\n", b"window = inf\n",
        b"init = 100000000000\n", b"trials = 1000000000000\n", b"depots = 7\n", b"seed = -1\n",
        b"policy = 'nope'\n", b"dornes = 4\n", b"graph = '/etc/passwd'\n", b"graph = 'gamma99'\n",
        b"graph = 'tree'\n", b"[scoba]\nmax_tasks = 0\n", b"[scoba]\nnope = 1\n", b"drones = { a = 1 }\n",
        b"horizon = 0\n", b"p_new = 2.0\n", b"max_rounds = 0\n", b"ties = 'nosuch'\n", b"sensing_radius_km = 1e30\n",
        b"policy = 'scoba'\ngraph = 'ring'\n", b"= = =\n", b"\x00\x00", b"a = 1\na = 2\n",
    ]
    texts += [bytes(rng.randrange(256) for _ in range(rng.randrange(1, 200))) for _ in range(10)]
    texts += [(rng.choice(["drones", "horizon", "window", "p_new", "depots"]) + " = "
               + rng.choice(["-5", '"x"', "[1]", "1e400", "true"]) + "\n").encode() for _ in range(10)]
    files = []
    for i, text in enumerate(texts):
        p = d / f"c{i}.toml"
        p.write_bytes(text)
        files.append(str(p))
    for i, text in enumerate([b"[1, 2]", b"null", b'"drones"', b"3", b"[" * 5000 + b"]" * 5000, b'{"drones": "3"}',
                              b'{"drones": 1e999}', b"\xff{}", b'{"graph": "/etc/shadow"}']):
        p = d / f"j{i}.json"
        p.write_bytes(text)
        files.append(str(p))
    return files + [str(d), str(d / "missing.toml"), "bad\x00name.toml"]


def _graphs(rng, d):
    texts = [b"1 1\n", b"1 " + b"9" * 5000 + b"\n", "1 \u0663\n".encode(), "\u00b2 1\n".encode(), b"\xff\xfe 1 2\n",
             b"0 1\n", b"1 99\n", b"1 2 3\n", b"1\n", b"a b\n", b"1 -> 2 -> 3\n", b"-1 2\n"]
    texts += [b"x" + bytes(rng.randrange(256) for _ in range(rng.randrange(1, 100))) for _ in range(10)]
    files = []
    for i, text in enumerate(texts):
        p = d / f"g{i}.txt"
        p.write_bytes(b"1 2\n" + text)
        files.append(str(p))
    return files


def _plans(rng, d):
    texts = [b"\xff\xfe", b"faults = [" * 3000 + b"]" * 3000, b"faults = 3\n", b"faults = 'x'\n",
             b"[[faults]]\nkind = 'melt-hub'\nat = 1\n", b"[[faults]]\nkind = 'kill-hub'\nat = 3\n",
             b"[[faults]]\nkind = 'kill-hub'\nhub = 3\nat = 20\nuntil = 10\n",
             b"[[faults]]\nkind = 'kill-hub'\nhub = 99\nat = 2\n", b"[[faults]]\nkind = 'stall-hub'\nhub = 1\nat = 3\n",
             b"[[faults]]\nkind = 'delay-link'\nhub = 1\nat = 3\nuntil = 5\ndelay_ms = nan\n",
             b"[[faults]]\nkind = 'delay-link'\nhub = 1\nat = 3\nuntil = 5\ndelay_ms = inf\n",
             b"[[faults]]\nkind = 'restart-router'\nat = -1\n", b"other = 1\n", b"[[faults]]\nkind = 1\nat = 1\n"]
    texts += [bytes(rng.randrange(256) for _ in range(rng.randrange(1, 100))) for _ in range(6)]
    files = []
    for i, text in enumerate(texts):
        p = d / f"f{i}.toml"
        p.write_bytes(text)
        files.append(str(p))
    return files + [str(d)]


def _damaged(rng, d, recording):
    data = recording.read_bytes()
    out = []
    for i in range(40):
        b = bytearray(data)
        kind = i % 4
        if kind == 0:
            b = b[:rng.randrange(len(b))]
        elif kind == 1:
            for _ in range(rng.randrange(1, 6)):
                b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
        elif kind == 2:
            start = rng.randrange(len(b))
            b[start:start + rng.randrange(1, 2000)] = bytes(rng.randrange(256) for _ in range(64))
        else:
            b[rng.randrange(8, 200)] ^= 0xFF  # the first records: header, metadata, first chunk
        p = d / f"r{i}.mcap"
        p.write_bytes(bytes(b))
        out.append(str(p))
    for name, content in (("empty.mcap", b""), ("text.mcap", b"hello\n"), ("magic.mcap", data[:8])):
        (d / name).write_bytes(content)
        out.append(str(d / name))
    return out + [str(d), str(d / "missing.mcap")]


def test_hostile_input_to_every_command_is_one_line_and_exit_2(capsys, tmp_path, recording):
    rng = random.Random(12)
    cases: list[tuple[list[str], set[int]]] = []
    for c in _configs(rng, tmp_path):
        for command in (["simulate", "--config", c], ["compare", "--config", c], ["run", "--config", c],
                        ["optimum", "--config", c], ["acl", "--config", c],
                        ["world", "--sim-config", c, "--run", "r", "--connect", DEAD],
                        ["hub", "--hub", "1", "--sim-config", c, "--run", "r", "--connect", DEAD],
                        ["planner", "--sim-config", c, "--run", "r", "--connect", DEAD]):
            cases.append((command, {2}))
    for g in _graphs(rng, tmp_path):
        cases += [(["graph", "--graph", g], {2}), (["simulate", "--graph", g], {2}), (["run", "--graph", g], {2})]
    cases += [(["graph", "--depots", n], {2}) for n in ("0", "-3", "9" * 5000, "100000")]
    for f in _plans(rng, tmp_path):
        cases.append((["run", "--faults", f, "--horizon", "5"], {2}))
    for f in _configs(rng, tmp_path)[:15]:
        cases.append((["sweep", f, "--out", str(tmp_path / "sw")], {2}))
    cases += [(["router", "--zenoh-config", f], {2}) for f in _configs(rng, tmp_path)[:10]]
    cases += [(["report", str(tmp_path / "missing")], {2}), (["bench", "--configs", "x/y"], {2}),
              (["bench", "--trials", "0"], {2}), (["replay", str(recording), "--connect", DEAD], {2}),
              (["replay", str(recording), "--connect", "nonsense"], {2}),
              (["replay", str(recording), "--connect", DEAD, "--credentials", str(tmp_path / "none")], {2}),
              (["replay", str(recording), "--connect", DEAD, "--speed", "nan"], {2}),
              (["plot", str(recording), "--trial", "7", "--out", str(tmp_path / "p")], {2}),
              (["plot", str(recording), "--trial", "-1"], {2}),
              (["plot", str(recording), "--out", "/proc/no/such"], {2}),
              (["world", "--run", "a/b", "--connect", DEAD], {2}), (["hub", "--hub", "9", "--run", "r"], {2}),
              (["record", "--run", "r", "--out", str(tmp_path / "o.mcap"), "--connect", DEAD], {2}),
              (["acl", "--credentials-dir", str(recording)], {2}), (["simulate", "--depots", "7"], {2})]
    damaged = _damaged(rng, tmp_path, recording)
    for i, r in enumerate(damaged):
        cases += [(["analyze", r], {0, 2}), (["analyze", r, "--json"], {0, 2}), (["audit", r], {0, 1, 2}),
                  (["replay", r, "--connect", DEAD], {2})]
        if i % 10 == 0:  # drawing takes a second: a few suffice
            cases.append((["plot", r, "--out", str(tmp_path / "plots")], {0, 2}))
    failures, slow = [], []
    for argv, allowed in cases:
        try:
            code, out, err, took = call(capsys, argv)
        except Exception as e:  # a traceback: the input was not handled
            failures.append(f"{argv[:3]}: {type(e).__name__}: {e}"[:300])
            continue
        slow.append((took, argv[:2]))
        if code not in allowed:
            failures.append(f"{argv[:3]}: exit {code} (allowed {allowed}): {err.strip()[:200]}")
        elif code == 2 and (len(err.strip().splitlines()) != 1 or out):
            failures.append(f"{argv[:3]}: exit 2 with {len(err.strip().splitlines())} line(s) on stderr")
        elif took > 30:
            failures.append(f"{argv[:3]}: took {took:.1f} s")
    print(f"{len(cases)} hostile inputs, {len(failures)} failure(s), slowest {max(slow)[0]:.2f} s ({max(slow)[1]})")
    assert len(cases) >= 300
    assert failures == [], "\n".join(failures)


def test_a_recorded_graph_naming_a_local_file_leaks_none_of_it(tmp_path):
    secret = tmp_path / "secret.txt"
    secret.write_text("hunter2 is the password\n")
    with pytest.raises(ConfigError) as e:
        load(graph=str(secret))
    assert "hunter2" not in str(e.value) and "secret.txt:1" in str(e.value)
