import numpy as np
import pytest

from world.scenario import Conflict, Scenario, city_map, depot_locations, haversine_km, package_box


def test_haversine_uses_radians():
    # One degree of longitude at 37.75 N is about 88 km (the references' degrees-in-cos metric says 110).
    assert haversine_km(37.75, -122.5, 37.75, -121.5) == pytest.approx(87.99, abs=0.1)
    assert haversine_km(37.0, -122.0, 38.0, -122.0) == pytest.approx(111.19, abs=0.05)


def test_matrix_and_points():
    cmap = city_map()
    assert cmap.points.shape == (100, 2)
    assert cmap.minutes.shape == (100, 100)
    assert np.isinf(cmap.minutes).sum() == 577
    assert np.all(np.diag(cmap.minutes) == 0)


def test_snap_finds_the_point_itself():
    cmap = city_map()
    np.testing.assert_array_equal(cmap.snap(cmap.points[:, 0], cmap.points[:, 1]), np.arange(100))


@pytest.mark.parametrize("modes", [{}, {"snap_in_degrees": True}, {"travel_matrix_order": True},
                                   {"travel_matrix_order": True, "snap_in_degrees": True}])
def test_snap_is_the_nearest_point_a_kd_tree_finds(modes):
    from scipy.spatial import cKDTree

    from world.scenario import CityMap

    cmap = CityMap(**modes)
    rng = np.random.default_rng(7)
    # the widest package box (conflict "low") and every depot
    lat = np.concatenate([rng.uniform(37.67, 37.84, 50_000), *(depot_locations(n)[:, 0] for n in (5, 6, 10))])
    lon = np.concatenate([rng.uniform(-122.55, -122.35, 50_000), *(depot_locations(n)[:, 1] for n in (5, 6, 10))])
    _, nearest = cKDTree(np.column_stack(cmap._project(cmap.points[:, 0], cmap.points[:, 1]))).query(
        np.column_stack(cmap._project(lat, lon)))
    snapped = np.concatenate([cmap.snap(lat[i:i + 1000], lon[i:i + 1000]) for i in range(0, len(lat), 1000)])
    np.testing.assert_array_equal(snapped, nearest)
    assert len(set(snapped)) == len(cmap.points)


def test_mean_travel_reads_the_matrix_and_falls_back_on_the_diagonal():
    cmap = city_map()
    scenario = Scenario(depot_locations(5))
    hub_points = cmap.snap(scenario.hubs[:, 0], scenario.hubs[:, 1])
    target = 42
    mu, _ = scenario.mean_travel([cmap.points[target, 0]], [cmap.points[target, 1]])
    np.testing.assert_allclose(mu[0], cmap.minutes[hub_points, target])
    # A package at (almost) the hub's own position: distance / 0.00777 km/s.
    lat, lon = scenario.hubs[0] + 1e-4
    mu, visible = scenario.mean_travel([lat], [lon])
    d = haversine_km(scenario.hubs[0, 0], scenario.hubs[0, 1], lat, lon)
    assert mu[0, 0] == pytest.approx(d / 0.00777 / 60)
    assert visible[0, 0]


def test_sensing_region_is_a_5_km_disk():
    scenario = Scenario(depot_locations(5))
    lat0, lon0 = scenario.hubs[0]
    north = 4.99 / 111.19
    _, visible = scenario.mean_travel([lat0 + north, lat0 + 5.02 / 111.19], [lon0, lon0])
    assert visible[0, 0] and not visible[1, 0]


def test_boxes_follow_depot_count_and_conflict():
    assert package_box(5, Conflict.NOMINAL) == package_box(5, Conflict.MID)
    high, low = package_box(5, Conflict.HIGH), package_box(5, Conflict.LOW)
    assert (high.lat[1] - high.lat[0]) < (low.lat[1] - low.lat[0])
    assert package_box(10, Conflict.NOMINAL).lat == (37.69, 37.78)
    assert len(depot_locations(6)) == 6 and len(depot_locations(10)) == 10
