"""The reference behaviours as switches: each changes what it says and nothing else; all off by default."""

import functools
import json
import math

import numpy as np
import pytest

from comms import cli
from agents import setup
from comms.local import run_episode
from agents.registry import load_config as load
from world.config import ConfigError, SimulationConfig
from world.reference import ALL_ON, POLICIES, SWITCHES, ReferenceCompat, parse_switches
from world.scenario import (UNREACHABLE_SECONDS, CityMap, Scenario, _paper_code_points, _tables, city_map,
                            depot_locations, haversine_km, reference_distance_km)
from world.streams import EpisodeStreams
from world.tasks import generate_tasks
from world.travel import Spread

POLICY_NAMES = ("ibr", "edd", "hungarian", "scoba")
ALL_ON_CONFIG = load(None, reference=ALL_ON.model_dump())
SHORT = {"horizon": 50, "arrivals_until": 30, "p_new": 1.0}  # busy: every switch shows in a few trials


def test_every_switch_is_off_by_default_and_named_in_one_place():
    assert SimulationConfig().reference == ReferenceCompat()
    assert not any(ReferenceCompat().model_dump().values())
    assert all(ALL_ON.model_dump().values()) and set(ALL_ON.model_dump()) == set(SWITCHES) == set(POLICIES)
    assert parse_switches("round_initial, edd_latest_deadline") == {"round_initial": True, "edd_latest_deadline": True}
    with pytest.raises(ValueError, match="unknown reference switch 'bogus'"):
        parse_switches("round_initial,bogus")


@functools.cache
def _trace(policy: str, switch: str | None, trial: int, full: bool = False) -> tuple:
    reference = {switch: True} if switch else {}
    r = run_episode(load(None, policy=policy, reference=reference, **({} if full else SHORT)), trial)
    return r.packages, r.dispatches, tuple((o.task, o.delivered, o.drone, o.time) for o in r.outcomes)


# IBR's welfare differs only when a drone weighs joining a package another drone already chose, which
# is rare under full communication (1 trial in 4 at the default configuration): tested on the policy
# itself (tests/agents/test_reference_policies.py). EDD meets a hopeless package first only once the
# busy start is over: a full episode.
RARE = {"at_least_one_welfare"}
FULL = {"edd_ignores_p"}


@pytest.mark.parametrize("switch", SWITCHES)
def test_a_switch_changes_the_episodes_of_the_policies_that_read_it_and_no_other(switch):
    for policy in POLICY_NAMES:
        if policy in POLICIES[switch]:  # some short trial shows it
            if switch in RARE:
                continue
            full = switch in FULL
            assert any(_trace(policy, switch, i, full) != _trace(policy, None, i, full) for i in range(4)), (switch, policy)
        else:
            assert _trace(policy, switch, 0) == _trace(policy, None, 0), (switch, policy)


def test_the_travel_matrix_order_pairs_the_paper_codes_points_with_the_original_rows():
    paper, ref = city_map(), CityMap(travel_matrix_order=True)
    points, seconds, _, _ = _tables()
    theirs = seconds.T  # the paper code's file: row = from
    keep = np.flatnonzero((theirs < UNREACHABLE_SECONDS).all(axis=1))
    assert len(keep) == 28 and len(ref.points) == 28 and np.isfinite(ref.minutes).all()
    assert np.array_equal(ref.points, _paper_code_points()[keep])
    assert np.allclose(ref.minutes, theirs[np.ix_(keep, keep)] / 60.0)
    # the same 100 points in another order: the pairing, not the coordinates, is the defect
    assert np.allclose(np.sort(_paper_code_points(), axis=0), np.sort(points, axis=0))
    assert not np.allclose(_paper_code_points(), points)
    # what a hub senses is unchanged; mean travel times are not
    hubs = depot_locations(5)
    a, b = Scenario(hubs), Scenario(hubs, city=ref)
    lat, lon = np.linspace(37.71, 37.79, 40), np.linspace(-122.50, -122.40, 40)
    (mu_a, in_a), (mu_b, in_b) = a.mean_travel(lat, lon), b.mean_travel(lat, lon)
    assert np.array_equal(in_a, in_b) and not np.allclose(mu_a, mu_b)
    assert paper.points.shape == (100, 2)


def test_snapping_in_degrees_changes_only_which_point_is_nearest():
    km, deg = city_map(), city_map(snap_in_degrees=True)
    assert np.array_equal(km.snap(km.points[:, 0], km.points[:, 1]), np.arange(100))
    assert np.array_equal(deg.snap(km.points[:, 0], km.points[:, 1]), np.arange(100))
    rng = np.random.default_rng(1)
    lat, lon = rng.uniform(37.71, 37.79, 2000), rng.uniform(-122.50, -122.40, 2000)
    a, b = km.snap(lat, lon), deg.snap(lat, lon)
    assert 0 < (a != b).sum() < 400
    # the degree metric counts a degree of longitude as much as one of latitude: it prefers the point
    # with the smaller |dlon| among the two
    differ = np.flatnonzero(a != b)
    dlon = lambda idx: np.abs(km.points[idx, 1] - lon[differ])  # noqa: E731
    assert (dlon(b[differ]) <= dlon(a[differ]) + 1e-12).mean() > 0.9
    assert np.array_equal(km.minutes, deg.minutes)


def test_degrees_in_cos_stretches_east_west_distances_and_changes_only_distances():
    lat0, lon0 = 37.75, -122.45
    ns = reference_distance_km(lat0, lon0, lat0 + 0.01, lon0) / haversine_km(lat0, lon0, lat0 + 0.01, lon0)
    ew = reference_distance_km(lat0, lon0, lat0, lon0 + 0.01) / haversine_km(lat0, lon0, lat0, lon0 + 0.01)
    assert ns == pytest.approx(110.25 / 111.195, rel=1e-3)
    assert ew == pytest.approx(abs(math.cos(lat0)) / math.cos(math.radians(lat0)) * 110.25 / 111.195, rel=1e-3)
    assert ew > 1.25
    hubs = depot_locations(5)
    a, b = Scenario(hubs), Scenario(hubs, degrees_in_cos=True)
    rng = np.random.default_rng(2)
    lat, lon = rng.uniform(37.71, 37.79, 3000), rng.uniform(-122.50, -122.40, 3000)
    (mu_a, in_a), (mu_b, in_b) = a.mean_travel(lat, lon), b.mean_travel(lat, lon)
    assert in_b.sum() < in_a.sum()
    same_point = a._hub_points[None, :] == city_map().snap(lat, lon)[:, None]
    assert np.array_equal(mu_a[~same_point], mu_b[~same_point])  # the matrix is read the same
    assert not np.allclose(mu_a[same_point], mu_b[same_point])  # the fallback uses the distance


def test_whole_minute_travel_rounds_each_leg_and_floors_it_at_one_minute():
    base = load(None, **SHORT)
    on = load(None, reference={"whole_minute_travel": True}, **SHORT)
    w0, w1 = setup.world(base, 0), setup.world(on, 0)
    assert w0.tasks == w1.tasks
    drone, task = 0, next(k.id for k in w0.tasks if w0.visible[k.id, 0] and math.isfinite(w0._mu[k.id][0]))
    for w in (w0, w1):
        assert w.dispatch(0, 1, ((drone, task),)) == []
    f0, f1 = w0.flights[drone], w1.flights[drone]
    assert f1.arrive == max(1.0, round(f0.arrive)) and f1.arrive == int(f1.arrive)
    back0, back1 = f0.back - f0.leave, f1.back - f1.leave
    assert back1 == max(1.0, round(back0))
    w1._mu[task][0] = 0.01  # a leg of a few seconds still takes a minute
    w1._idle_from[1] = 0
    w1.hub_of[1] = 1
    w1.dispatch(0, 1, ((1, task),))
    assert w1.flights[1].arrive == 1.0


def test_round_initial_gives_22_packages_for_15_drones_and_an_explicit_init_wins():
    assert SimulationConfig().initial_packages == 23
    assert load(None, reference={"round_initial": True}).initial_packages == 22
    assert load(None, drones=5, reference={"round_initial": True}).initial_packages == 8  # round(7.5): to even
    assert load(None, init=30, reference={"round_initial": True}).initial_packages == 30
    a = setup.world(SimulationConfig(), 0)
    b = setup.world(load(None, reference={"round_initial": True}), 0)
    assert sum(k.reveal == 0 for k in a.tasks) == 23 and sum(k.reveal == 0 for k in b.tasks) == 22


def test_planner_half_width_and_at_least_one_welfare_set_the_existing_options():
    c = load(None, reference={"planner_half_width": True, "at_least_one_welfare": True})
    assert c.planner is Spread.HALF_WIDTH and c.spread is Spread.STD and c.ibr_welfare == "at-least-one"
    assert load(None, planner_spread="half-width", reference={"planner_half_width": True}).planner is Spread.HALF_WIDTH
    with pytest.raises(ConfigError, match="contradicts the reference switch planner_half_width"):
        load(None, planner_spread="std", reference={"planner_half_width": True})
    assert load(None, welfare="max", reference={"at_least_one_welfare": True}).ibr_welfare == "at-least-one"
    for config in (c, ALL_ON_CONFIG):  # a dumped configuration (a recording's, compare's) validates again
        assert type(config).model_validate_json(config.model_dump_json()) == config


def test_the_package_stream_is_the_same_on_every_map_but_for_the_cells():
    box = setup.package_box(5, "nominal")
    streams = [EpisodeStreams.of(0, 3).tasks for _ in range(2)]
    a = generate_tasks(streams[0], box, initial=23, p_new=0.5, window=30, arrivals_until=100)
    b = generate_tasks(streams[1], box, initial=23, p_new=0.5, window=30, arrivals_until=100,
                       city=CityMap(travel_matrix_order=True))
    assert [(k.reveal, k.start, k.deadline, k.lat, k.lon) for k in a] == [(k.reveal, k.start, k.deadline, k.lat, k.lon)
                                                                          for k in b]
    assert max(k.cell for k in b) < 28 and [k.cell for k in a] != [k.cell for k in b]


def test_the_cli_takes_switches_reports_them_and_refuses_unknown_ones_in_one_line(tmp_path, capsys):
    assert cli.main(["simulate", "--reference", "round_initial,bogus"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "unknown reference switch 'bogus'" in err
    (tmp_path / "c.toml").write_text("[reference]\nround_initial = true\n")
    assert cli.main(["simulate", "--config", str(tmp_path / "c.toml"), "--reference", "edd_latest_deadline",
                     "--policy", "edd", "--horizon", "5", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["reference"] == dict.fromkeys(SWITCHES, False) | {"round_initial": True, "edd_latest_deadline": True}
    assert out["init"] == 22
    assert cli.main(["simulate", "--reference-compat", "--horizon", "5", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["reference"] == dict.fromkeys(SWITCHES, True)
    (tmp_path / "bad.toml").write_text("[reference]\nround_inital = true\n")
    assert cli.main(["simulate", "--config", str(tmp_path / "bad.toml")]) == 2
    assert "unknown setting 'reference.round_inital'" in capsys.readouterr().err


@pytest.mark.parametrize("policy", sorted({p for ps in POLICIES.values() for p in ps}))
def test_the_hubs_read_absolute_deadline_p_as_the_switches_for_their_policy_say(policy):
    """setup.absolute_deadline reads the switch and the policies it concerns without copying the
    switches (ReferenceCompat.for_policy): the same answer, switch on or off."""
    for reference in (ReferenceCompat(), ALL_ON, ReferenceCompat(absolute_deadline_p=True)):
        config = SimulationConfig(policy=policy, reference=reference)
        assert setup.absolute_deadline(config) == reference.for_policy(policy).absolute_deadline_p
    every_switch = SimulationConfig(policy=policy, reference=ALL_ON)
    assert setup.absolute_deadline(every_switch) == (policy in ("hungarian", "scoba"))
