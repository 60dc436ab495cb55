import json
from dataclasses import dataclass, field
from typing import NamedTuple

import pytest
from pydantic import ValidationError, model_validator

from comms.bus import wire
from comms.bus.acl import access_control, router_config
from world import messages as m
from world.graphs import build
from world.messages import Arrival, ArrivalOutcome, TickReport
from world.results import EpisodeResult, PackageOutcome
from world.tasks import Task

ENC = "application/json;"


def test_round_trip_of_a_tick_report():
    report = TickReport(3, 2, (Task(7, 3, 20.5, 40.0, 37.75, -122.45, 12),),
                        (Arrival(4, 1, 2.5, ArrivalOutcome.FOUND_DONE),), (3, 5))
    msg = wire.TickReportMsg.of(0, report)
    back = wire.decode("k", ENC + "TickReportMsg", msg.model_dump_json().encode())
    assert back == msg and back.core() == report


@pytest.mark.parametrize("model,core", [
    (wire.ProposalMsg, m.Proposal(4, 2, 3, ((1, 2), (3, 4)), True, 0.25)),
    (wire.HubStatusMsg, m.HubStatus(4, 3, (7, 8))),
    (wire.CommitMsg, m.Commit(4, 2, (5,))),
    (wire.Sensed, TickReport(0, 1, (Task(0, 0, 1.0, 2.0, 37.7, -122.4, 0),), (), (0,), attempted=(3,))),
])
def test_each_wire_model_is_its_core_type_with_the_trial_first(model, core):
    assert list(model.model_fields)[:len(core._fields) + 1] == ["trial", *core._fields]
    msg = model.of(5, core)
    back = wire.decode("k", ENC + wire.schema_name(msg), msg.model_dump_json().encode())
    assert type(back) is model and back.trial == 5 and back.core() == core


def test_a_core_field_is_a_wire_field_with_its_bound():
    class Probe(NamedTuple):
        t: m.NonNegative
        hub: m.HubId
        extra: tuple[m.NonNegative, ...] = ()

    @wire.derived(Probe)
    class ProbeMsg(wire.InTrial[Probe]):
        pass

    assert ProbeMsg.of(0, Probe(1, 2, (3,))).core() == Probe(1, 2, (3,))
    assert ProbeMsg.model_validate_json(b'{"trial":0,"t":1,"hub":2}').core() == Probe(1, 2)  # () may be left out
    for bad in (b'{"trial":0,"t":1,"hub":0}', b'{"trial":0,"t":1,"hub":2,"extra":[-1]}', b'{"trial":0,"hub":2}',
                b'{"trial":0,"t":1,"hub":2,"other":1}'):
        with pytest.raises(ValidationError):
            ProbeMsg.model_validate_json(bad)


def test_a_dataclass_core_type_keeps_its_lists_and_optional_fields_and_the_class_its_validators():
    @dataclass(frozen=True)
    class Leg:
        drone: m.NonNegative
        arrived: float | None

    @dataclass
    class Trip:
        legs: list[Leg]
        marks: list[m.HubId]
        best: Leg | None = None
        seen: list[m.NonNegative] = field(default_factory=list)
        note: float | None = None

    @wire.derived(Leg)
    class LegMsg(wire.Derived[Leg]):
        pass

    @wire.derived(Trip)
    class TripMsg(wire.InTrial[Trip]):
        @model_validator(mode="after")
        def _some_leg(self) -> "TripMsg":
            if not self.legs:
                raise ValueError("no leg")
            return self

    trip = Trip([Leg(1, None), Leg(2, 3.5)], [1, 2], Leg(2, 3.5), [4])
    msg = TripMsg.of(0, trip)
    assert msg.legs[0].arrived is None and msg.marks == (1, 2) and msg.best.drone == 2
    back = TripMsg.model_validate_json(msg.model_dump_json()).core()
    assert back == trip and type(back.legs) is list and type(back.seen) is list and type(back.legs[0]) is Leg
    assert TripMsg.of(0, Trip([Leg(1, 2.0)], [])).core() == Trip([Leg(1, 2.0)], [])  # best None stays None
    # a field defaulting to nothing may be left out, one without a default may not
    assert TripMsg.model_validate_json(b'{"trial":0,"legs":[{"drone":1,"arrived":null}],"marks":[]}').core() == \
        Trip([Leg(1, None)], [])
    for bad in (b'{"trial":0,"legs":[{"drone":1,"arrived":null}]}', b'{"trial":0,"legs":[],"marks":[]}',
                b'{"trial":0,"legs":[{"drone":1}],"marks":[]}', b'{"trial":0,"legs":[{"drone":1,"arrived":1}],"marks":[0]}'):
        with pytest.raises(ValidationError):
            TripMsg.model_validate_json(bad)


RESULT = EpisodeResult(packages=2, delivered=1, wasted_trips=0, too_late_arrivals=0, dispatches=1, rejected=0,
                       outcomes=(PackageOutcome(0, True, 3, 12.5), PackageOutcome(1, False, -1, None)),
                       step_times=[0.001, 0.002], rounds=[1, 2], wall_time=0.5, gammas=[1, 1],
                       welfare=[(0, 0.5, 0.75), (1, 0.0, 0.25)])
# the bytes the world published for it when ResultsMsg was a model of its own, converted by hand
RESULTS = {"trial": 0, "packages": 2, "delivered": 1, "wasted_trips": 0, "too_late_arrivals": 0, "dispatches": 1,
           "rejected": 0, "outcomes": [{"task": 0, "delivered": True, "drone": 3, "time": 12.5},
                                       {"task": 1, "delivered": False, "drone": -1, "time": None}],
           "step_times": [0.001, 0.002], "rounds": [1, 2], "wall_time": 0.5, "gammas": [1, 1],
           "welfare": [[0, 0.5, 0.75], [1, 0.0, 0.25]]}


def test_results_travel_as_the_episode_result_they_are():
    msg = wire.ResultsMsg.of(0, RESULT)
    assert msg.model_dump_json() == json.dumps(RESULTS, separators=(",", ":")) and wire.schema_name(msg) == "ResultsMsg"
    back = wire.decode("k", ENC + "ResultsMsg", msg.model_dump_json().encode())
    assert back == msg and back.core() == RESULT and type(back.core().step_times) is list
    # a recording made before gamma and W/W* were in the results
    old = {k: v for k, v in RESULTS.items() if k not in ("gammas", "welfare")}
    core = wire.decode("k", ENC + "ResultsMsg", json.dumps(old).encode()).core()
    assert core.gammas == [] and core.welfare is None and core.outcomes == RESULT.outcomes


def _results_with(drop=(), **changes) -> bytes:
    body = {k: v for k, v in RESULTS.items() if k not in drop} | changes
    return json.dumps(body).replace('"NaN"', "NaN").replace('"Infinity"', "Infinity").encode()


def _outcome(**changes) -> list[dict]:
    return [RESULTS["outcomes"][0] | changes, RESULTS["outcomes"][1]]


@pytest.mark.parametrize("payload,reason", [
    (_results_with(drop=("step_times",)), "step_times: Field required"),  # a default in-process, not on the wire
    (_results_with(drop=("rounds",)), "rounds: Field required"),
    (_results_with(drop=("wall_time",)), "wall_time: Field required"),
    (_results_with(drop=("trial",)), "trial: Field required"),
    (_results_with(extra=1), "extra: Extra inputs are not permitted"),
    (_results_with(trial=-1), "trial: Input should be greater than or equal to 0"),
    (_results_with(packages="2"), "packages: Input should be a valid integer"),
    (_results_with(delivered=1.0), "delivered: Input should be a valid integer"),
    (_results_with(wall_time="NaN"), "wall_time: Input should be a finite number"),
    (_results_with(wall_time="Infinity"), "wall_time: Input should be a finite number"),
    (_results_with(wall_time=-0.5), "wall_time: Input should be greater than or equal to 0"),
    (_results_with(step_times=[0.1, -0.1]), "step_times.1: Input should be greater than or equal to 0"),
    (_results_with(step_times=[0.1, "NaN"]), "step_times.1: Input should be a finite number"),
    (_results_with(step_times=0.1), "step_times: Input should be a valid array"),
    (_results_with(rounds=[1, -1]), "rounds.1: Input should be greater than or equal to 0"),
    (_results_with(gammas=[1, 0]), "gammas.1: Input should be greater than or equal to 1"),
    (_results_with(gammas=None), "gammas: Input should be a valid array"),
    (_results_with(outcomes=_outcome(time="NaN")), "outcomes.0.time: Input should be a finite number"),
    (_results_with(outcomes=_outcome(time="12.5")), "outcomes.0.time: Input should be a valid number"),
    (_results_with(outcomes=_outcome(delivered=1)), "outcomes.0.delivered: Input should be a valid boolean"),
    (_results_with(outcomes=_outcome(drone=1.5)), "outcomes.0.drone: Input should be a valid integer"),
    (_results_with(outcomes=_outcome(task=-1)), "outcomes.0.task: Input should be greater than or equal to 0"),
    (_results_with(outcomes=_outcome(extra=1)), "outcomes.0.extra: Extra inputs are not permitted"),
    (_results_with(outcomes=[{"task": 0, "delivered": True, "drone": 3}]), "outcomes.0.time: Field required"),
    (_results_with(outcomes=[[0, True, 3, 12.5]]), "outcomes.0: Input should be an object"),
    (_results_with(welfare=[[0, 0.5]]), "welfare.0.2: Field required"),
    (_results_with(welfare=[[0, 0.5, 0.75, 1.0]]),
     "welfare.0: Tuple should have at most 3 items after validation, not 4"),
    (_results_with(welfare=[[0, 0.8, 0.75]]), ": Value error, step 0: dispatched welfare 0.8 above its optimum 0.75"),
    (_results_with(welfare=[[0, 0.0, 0.0]]), "welfare.0.2: Input should be greater than 0"),
    (_results_with(welfare=[[0, -0.1, 0.75]]), "welfare.0.1: Input should be greater than or equal to 0"),
    (_results_with(welfare=[[-1, 0.5, 0.75]]), "welfare.0.0: Input should be greater than or equal to 0"),
    (_results_with(welfare=[[0, "NaN", 0.75]]), "welfare.0.1: Input should be a finite number"),
    (_results_with(welfare=[0, 0.5, 0.75]), "welfare.0: Input should be a valid array"),
    (_results_with(welfare={"t": 0}), "welfare: Input should be a valid array"),
])
def test_malformed_results_are_rejected_for_what_they_get_wrong(payload, reason):
    with pytest.raises(wire.Rejected) as e:
        wire.decode("k", ENC + "ResultsMsg", payload)
    assert e.value.reason == f"invalid ResultsMsg: {reason}"


def test_every_key_the_run_builds_parses_back_to_the_kind_it_carries():
    keys = wire.Keys("r")
    built = {keys.start: ("world", "start"), keys.round: ("world", "round"), keys.commit: ("world", "commit"),
             keys.results: ("world", "results"), keys.info: ("world", "info"), keys.graph: ("world", "graph"),
             keys.viz_hubs: ("world", "viz", "hubs"), keys.viz_map: ("world", "viz", "map"),
             keys.tick(3): ("world", "tick", wire.HUB), keys.plan(3): ("planner", "to", wire.HUB),
             keys.sensed(3): ("hub", wire.HUB, "sensed")}
    for period in (None, 0, 12):
        built[keys.status_in(3, period)] = ("hub", wire.HUB, "status")
        built[keys.proposal_in(3, period)] = ("hub", wire.HUB, "proposal")
    assert set(built.values()) == set(wire.KINDS)
    for key, path in built.items():
        parsed = wire.Keys.parse(key)
        assert parsed is not None and parsed.run == "r" and parsed.path == path
        assert parsed.hub == ("3" if wire.HUB in path else None)
    assert wire.Keys.period_of(keys.proposal_in(3, 12)) == 12 and wire.Keys.period_of(keys.proposal(3)) is None
    assert keys.role_of(keys.alive("hub2")) == "hub2" and keys.role_of(wire.Keys("s").alive("hub2")) is None
    assert wire.Keys.parse("other/r/world/start") is None
    assert wire.Keys.period_of(keys.prefix + "/hub/p\u00b2/3/status") is None  # a digit that is no number


@pytest.mark.parametrize("payload,why", [
    (b'{"trial":0,"t":"3","hub":1,"idle":[]}', "t"),  # no coercion from strings
    (b'{"trial":0,"t":3,"hub":1,"idle":[],"extra":1}', "extra"),  # unknown field
    (b'{"trial":0,"t":3,"hub":0,"idle":[]}', "hub"),  # hubs are 1..H
    (b'{"trial":0,"t":-1,"hub":1,"idle":[]}', "t"),
    (b'not json', "invalid"),
])
def test_strict_validation(payload, why):
    with pytest.raises(wire.Rejected, match=why):
        wire.decode("k", ENC + "HubStatusMsg", payload)


def test_nan_and_unknown_schema_and_oversize_are_rejected():
    nan = b'{"trial":0,"t":1,"round":1,"hub":1,"choices":[],"changed":false,"planning_s":NaN}'
    with pytest.raises(wire.Rejected):
        wire.decode("k", ENC + "ProposalMsg", nan)
    with pytest.raises(wire.Rejected, match="unknown encoding"):
        wire.decode("k", ENC + "Nope", b"{}")
    with pytest.raises(wire.Rejected, match="unknown encoding"):
        wire.decode("k", "text/plain", b"{}")
    with pytest.raises(wire.Rejected, match="exceeds"):
        wire.decode("k", ENC + "HubStatusMsg", b" " * (wire.MAX_PAYLOAD + 1))


def test_keys_are_per_run_and_reject_wildcards():
    keys = wire.Keys("r1")
    assert keys.proposal(3) == "mrta/r1/hub/3/proposal" and keys.tick(2) == "mrta/r1/world/tick/2"
    with pytest.raises(ValueError):
        wire.Keys("a/b")
    with pytest.raises(ValueError):
        wire.Keys("*")


def _rules_for(acl, role):
    ids = {r for p in acl["policies"] if role in p["subjects"] for r in p["rules"]}
    return [r for r in acl["rules"] if r["id"] in ids]


def test_acl_follows_the_graph():
    g = build("gamma2", 5)  # hub 1 no longer observes hub 2
    keys = wire.Keys("r")
    acl = access_control(g, keys, planner=False)
    assert acl["default_permission"] == "deny"
    hears = {k for r in _rules_for(acl, "hub1") if r.get("flows") == ["egress"] and "put" in r["messages"]
             for k in r["key_exprs"]}
    assert keys.proposal(3) in hears and keys.proposal(2) not in hears and keys.status(2) not in hears
    assert keys.tick(1) in hears and keys.tick(2) not in hears
    assert keys.round in hears and keys.commit not in hears  # the commit comes with the next report
    publishes = {k for r in _rules_for(acl, "hub1") if r.get("flows") == ["ingress"] and "put" in r["messages"]
                 for k in r["key_exprs"]}
    assert publishes == {keys.status(1), keys.proposal(1)}
    hub2_hears = {k for r in _rules_for(acl, "hub2") if r.get("flows") == ["egress"] for k in r["key_exprs"]}
    assert keys.proposal(1) in hub2_hears
    recorder_puts = [r for r in _rules_for(acl, "recorder") if r.get("flows") == ["ingress"] and "put" in r["messages"]]
    assert recorder_puts == []


def test_the_watcher_hears_progress_and_results_and_publishes_nothing():
    keys = wire.Keys("r")
    for tls in (False, True):
        acl = access_control(build("ring", 5), keys, planner=False, tls=tls)
        rules = _rules_for(acl, "watcher")
        hears = {k for r in rules if r.get("flows") == ["egress"] and "put" in r["messages"] for k in r["key_exprs"]}
        assert hears == {keys.start, keys.commit, keys.results, keys.viz_all}
        assert not [r for r in rules if r.get("flows") == ["ingress"] and "put" in r["messages"]]
        asks = {k for r in rules if "query" in r["messages"] for k in r["key_exprs"]}
        assert asks == {"@/*/router"}  # where a router listens, from its admin space
        watches = {k for r in rules if "liveliness_token" in r["messages"] and r["flows"] == ["egress"]
                   for k in r["key_exprs"]}
        assert watches == {f"{keys.prefix}/alive/**"}  # the roles' tokens and the spares'
        local = [s for s in acl["subjects"] if s.get("link_protocols")]
        # over TLS the watcher on a router's Unix socket (no certificate there) has the same rules, no more
        assert local == ([{"id": "watcher-local", "usernames": ["watcher"], "link_protocols": ["unixsock-stream"]}]
                         if tls else [])
        assert not tls or _rules_for(acl, "watcher-local") == rules


def test_a_role_declares_only_its_own_token_and_its_spares_and_the_world_sees_no_spare():
    keys = wire.Keys("r")
    acl = access_control(build("ring", 5), keys, planner=False)
    for role in ("hub1", "recorder", "world"):
        declares = {k for r in _rules_for(acl, role) if "liveliness_token" in r["messages"]
                    and r["flows"] == ["ingress"] for k in r["key_exprs"]}
        assert declares == {keys.alive(role), keys.alive(f"{role}/spare/*")}
    world_sees = {k for r in _rules_for(acl, "world") if "liveliness_token" in r["messages"]
                  and r["flows"] == ["egress"] for k in r["key_exprs"]}
    assert world_sees == {keys.alive_all}  # one chunk under alive/: a spare's token is not a role's


def test_router_config_is_complete_and_json():
    conf = router_config(build("ring", 5), wire.Keys("r"), "/tmp/users.txt", planner=True)
    text = json.dumps(conf)
    assert conf["mode"] == "router" and conf["scouting"]["multicast"]["enabled"] is False
    assert conf["transport"]["auth"]["usrpwd"]["dictionary_file"] == "/tmp/users.txt"
    assert "planner" in text and json.loads(text) == conf


from hypothesis import given, settings, strategies as st

SCHEMAS = st.sampled_from(sorted(wire.MODELS) + ["Nope", ""])
JSONISH = st.recursive(st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
                       lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=8), c, max_size=5),
                       max_leaves=20)


@settings(max_examples=400, deadline=None)
@given(schema=SCHEMAS, payload=st.one_of(st.binary(max_size=200), JSONISH.map(lambda v: json.dumps(v).encode())))
def test_decode_rejects_anything_malformed_and_never_raises_otherwise(schema, payload):
    try:
        msg = wire.decode("k", "application/json;" + schema, payload)
    except wire.Rejected:
        return
    assert isinstance(msg, wire.MODELS[schema])
    assert wire.decode("k", "application/json;" + schema, msg.model_dump_json().encode()) == msg


@settings(max_examples=200, deadline=None)
@given(t=st.integers(-5, 10**7), hub=st.integers(-3, 100), drone=st.integers(-3, 10**6), extra=st.booleans())
def test_proposals_with_any_numbers_validate_or_are_rejected(t, hub, drone, extra):
    body = {"trial": 0, "t": t, "round": 1, "hub": hub, "choices": [[drone, 1]], "changed": False, "planning_s": 0.0}
    if extra:
        body["x"] = 1
    try:
        msg = wire.decode("k", "application/json;ProposalMsg", json.dumps(body).encode())
    except wire.Rejected:
        assert extra or t < 0 or hub < 1 or drone < 0
        return
    assert not extra and msg.t == t and msg.hub == hub


def test_each_key_carries_exactly_its_kind_and_a_hub_only_its_own():
    keys = wire.Keys("r")
    start = wire.EpisodeStart(trial=0, horizon=5)
    proposal = wire.ProposalMsg(trial=0, t=1, round=1, hub=3, choices=(), changed=False, planning_s=0.0)
    assert keys.misplaced(keys.start, start) is None and keys.misplaced(keys.proposal(3), proposal) is None
    assert "misplaced" in keys.misplaced(keys.status(1), start)  # a world kind on a hub's key
    assert "hub 3 on hub 1" in keys.misplaced(keys.proposal(1), proposal)  # another hub's on hub 1's key
    assert keys.misplaced(keys.status(3), proposal)  # the wrong kind of a hub's key
    assert keys.misplaced(wire.Keys("other").proposal(3), proposal)  # another run's key
    assert keys.misplaced(keys.sensed(3), wire.TickReportMsg(trial=0, t=0, hub=3, new_tasks=(), arrivals=(), idle=()))
    results = wire.ResultsMsg(trial=0, packages=0, delivered=0, wasted_trips=0, too_late_arrivals=0, dispatches=0,
                              rejected=0, outcomes=(), step_times=(), rounds=(), wall_time=0.0)
    assert keys.misplaced(keys.results, results) is None and keys.misplaced(keys.status(1), results)
    assert keys.misplaced(keys.prefix + "/hub/01/proposal", proposal.model_copy(update={"hub": 1}))


def test_secrets_and_configuration_replace_what_was_there_and_follow_no_link(tmp_path):
    import os
    import stat

    from comms.bus.acl import Credentials
    from comms.bus.private import private_write

    folder = tmp_path / "c"
    folder.mkdir()
    (folder / "users.txt").write_text("old\n")
    os.chmod(folder / "users.txt", 0o644)
    target = tmp_path / "elsewhere"
    target.write_text("keep\n")
    os.symlink(target, folder / "world.credentials")
    Credentials.generate(["world", "hub1"]).write(folder)
    for name in ("users.txt", "world.credentials", "hub1.credentials"):
        path = folder / name
        assert not path.is_symlink() and stat.S_IMODE(path.stat().st_mode) == 0o600
    assert target.read_text() == "keep\n"
    os.symlink(target, tmp_path / "config.json")
    private_write(tmp_path / "config.json", "{}")
    assert target.read_text() == "keep\n" and stat.S_IMODE((tmp_path / "config.json").stat().st_mode) == 0o600
