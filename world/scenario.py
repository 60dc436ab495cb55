"""The North San Francisco delivery scenario: Halton points, travel-time matrix, depots, package boxes.

The data files in ``world/data`` are copied from the project's shared scenario data; ``PROVENANCE.md``
beside them says where each comes from. Distances use the haversine formula on a spherical Earth (the
references pass degrees to ``cos``, which stretches east-west distances by about 26 %).

Mean travel time from a hub to a location: both ends are snapped to their nearest Halton point (a
search over locally projected kilometres) and the matrix entry is read, in minutes. When both ends snap
to the same point (a matrix diagonal entry of 0) the references fall back to distance / speed with a
speed of 0.00777 km/s; so does this module. The matrix sentinel 100000 s means unreachable and becomes
``inf`` (success probability 0).

Three reference behaviours are offered as switches (:mod:`world.reference`), none of them the paper's:
the paper code's point order with the matrix in its own order, only its 28 clean points
(``travel_matrix_order``); snapping by Euclidean distance in raw degrees (``snap_in_degrees``); the
references' distance with degrees passed to ``cos`` (``degrees_in_cos``).
"""

from __future__ import annotations

import enum
import functools
import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources

import numpy as np

from world.travel import Spread, inverse_half_width

EARTH_RADIUS_KM = 6371.0088
REFERENCE_KM_PER_DEGREE = 110.25
UNREACHABLE_SECONDS = 100000.0
FALLBACK_SPEED_KM_PER_S = 0.00777
SENSING_RADIUS_KM = 5.0
DEPOT_COUNTS = (5, 6, 10)


class Conflict(str, enum.Enum):
    """Spatial-conflict level: which box packages are drawn from.

    ``nominal`` is the box that goes with the depot count (the SCoBA box for 5 depots, the paper's
    code's boxes for 6 and 10); ``low``, ``mid`` and ``high`` are the paper's conflict levels (Mid is
    the 5-depot nominal box).
    """

    NOMINAL = "nominal"
    LOW = "low"
    MID = "mid"
    HIGH = "high"


@dataclass(frozen=True)
class Box:
    lat: tuple[float, float]
    lon: tuple[float, float]


def haversine_km(lat1, lon1, lat2, lon2) -> np.ndarray:
    """Great-circle distance in kilometres (inputs in degrees, broadcastable)."""
    phi1, phi2 = np.radians(lat1), np.radians(lat2)
    dphi = phi2 - phi1
    dlmb = np.radians(np.asarray(lon2) - np.asarray(lon1))
    a = np.sin(dphi / 2) ** 2 + np.cos(phi1) * np.cos(phi2) * np.sin(dlmb / 2) ** 2
    return 2 * EARTH_RADIUS_KM * np.arcsin(np.sqrt(a))


def reference_distance_km(lat1, lon1, lat2, lon2) -> np.ndarray:
    """The references' distance: ``110.25 sqrt(dlat^2 + (dlon cos(lat1))^2)`` with lat1 in degrees handed
    to ``cos`` as if radians (cos(37.7 rad) is about 1, so east-west distances come out about 26 % long)."""
    dlat = np.asarray(lat2, float) - np.asarray(lat1, float)
    dlon = (np.asarray(lon2, float) - np.asarray(lon1, float)) * np.cos(np.asarray(lat1, float))
    return REFERENCE_KM_PER_DEGREE * np.sqrt(dlat**2 + dlon**2)


def _data_text(name: str) -> str:
    return resources.files("world").joinpath("data", name).read_text()


@functools.cache
def _tables() -> tuple[np.ndarray, np.ndarray, dict, dict]:
    points = np.loadtxt(_data_text("halton_points.csv").splitlines(), delimiter=",", skiprows=1)
    seconds = np.loadtxt(_data_text("travel_time_seconds.csv").splitlines(), delimiter=",")
    depots = tomllib.loads(_data_text("depots.toml"))["depots"]
    boxes = tomllib.loads(_data_text("boxes.toml"))["boxes"]
    return points[:, 1:3].copy(), seconds, depots, boxes


@functools.cache
def _paper_code_points() -> np.ndarray:
    return np.loadtxt(_data_text("halton_points_paper_code_order.csv").splitlines(), delimiter=",", skiprows=1)


class CityMap:
    """The city: Halton points with their travel-time matrix, and nearest-point snapping.

    ``travel_matrix_order`` (a reference defect): the points in the paper code's order (a ball tree's
    internal order) paired with the matrix in its original order, read as that code's file stores it
    (transposed: row = from), keeping only the points whose rows there hold no unreachable entry (28).
    ``snap_in_degrees``: the nearest point by Euclidean distance in raw degrees (the references' ball
    tree), instead of in local kilometres.
    """

    def __init__(self, travel_matrix_order: bool = False, snap_in_degrees: bool = False) -> None:
        points, seconds, _, _ = _tables()
        if travel_matrix_order:
            seconds = seconds.T
            keep = np.flatnonzero((seconds < UNREACHABLE_SECONDS).all(axis=1))
            points, seconds = _paper_code_points()[keep], seconds[np.ix_(keep, keep)]
        self.points = points
        minutes = seconds / 60.0
        minutes[seconds >= UNREACHABLE_SECONDS] = np.inf
        self.minutes = minutes
        self._lat0 = math.radians(float(points[:, 0].mean()))
        self._degrees = snap_in_degrees
        self._x, self._y = self._project(points[:, 0], points[:, 1])

    def _project(self, lat, lon) -> tuple[np.ndarray, np.ndarray]:
        """Local equirectangular kilometres (x, y): exact enough over a city to find the nearest point
        (or the raw degrees, under ``snap_in_degrees``)."""
        lat, lon = np.asarray(lat, float), np.asarray(lon, float)
        if self._degrees:
            return lat, lon
        k = math.pi / 180.0 * EARTH_RADIUS_KM
        return lat * k, lon * k * math.cos(self._lat0)

    def snap(self, lat, lon) -> np.ndarray:
        """Index (0-based) of the nearest Halton point of each location: an exhaustive search over the
        100 points (a k-d tree's answer, without SciPy's import in every process that snaps)."""
        x, y = self._project(np.atleast_1d(lat), np.atleast_1d(lon))
        d2 = (x[:, None] - self._x) ** 2 + (y[:, None] - self._y) ** 2
        return d2.argmin(axis=1)


@functools.cache
def city_map(travel_matrix_order: bool = False, snap_in_degrees: bool = False) -> CityMap:
    return CityMap(travel_matrix_order, snap_in_degrees)


def depot_locations(depots: int) -> np.ndarray:
    """(H, 2) latitude, longitude of the hubs of a depot set; hub 1 first."""
    if depots not in DEPOT_COUNTS:
        raise ValueError(f"depots must be one of {DEPOT_COUNTS}, not {depots}")
    table = _tables()[2][str(depots)]
    return np.column_stack([table["lat"], table["lon"]])


@functools.lru_cache(maxsize=32)
def package_box(depots: int, conflict: Conflict) -> Box:
    """The box packages are drawn from, as the paper's code chooses it."""
    boxes = _tables()[3]
    name = {
        Conflict.NOMINAL: {5: "nominal", 6: "depots6", 10: "depots10"}[depots],
        Conflict.LOW: "low",
        Conflict.MID: "nominal",
        Conflict.HIGH: "high",
    }[Conflict(conflict)]
    return Box(lat=tuple(boxes[name]["lat"]), lon=tuple(boxes[name]["lon"]))


@dataclass(frozen=True)
class Scenario:
    """Hubs placed on the city map; answers the two geometric questions of the model:
    mean travel time hub -> location and whether a location lies in a hub's sensing region.
    ``degrees_in_cos``: distances by the references' metric (:func:`reference_distance_km`)."""

    hubs: np.ndarray  # (H, 2) lat, lon
    sensing_radius_km: float = SENSING_RADIUS_KM
    city: CityMap = field(default_factory=city_map)
    degrees_in_cos: bool = False

    @property
    def n_hubs(self) -> int:
        return len(self.hubs)

    @functools.cached_property
    def _hub_points(self) -> np.ndarray:
        return self.city.snap(self.hubs[:, 0], self.hubs[:, 1])

    def distance_km(self, lat, lon) -> np.ndarray:
        """(K, H) distance from each location to each hub."""
        lat = np.atleast_1d(np.asarray(lat, float))[:, None]
        lon = np.atleast_1d(np.asarray(lon, float))[:, None]
        metric = reference_distance_km if self.degrees_in_cos else haversine_km
        return metric(self.hubs[None, :, 0], self.hubs[None, :, 1], lat, lon)

    def mean_travel(self, lat, lon, cells=None) -> tuple[np.ndarray, np.ndarray]:
        """(K, H) mean travel time in minutes from every hub to each location, and (K, H) whether each
        location is in each hub's sensing region. ``cells``: the locations' nearest Halton points, if
        already known."""
        cmap = self.city
        loc_points = cmap.snap(lat, lon) if cells is None else np.asarray(cells, dtype=np.intp)
        hub_points = self._hub_points
        mu = cmap.minutes[hub_points[None, :], loc_points[:, None]]
        dist = self.distance_km(lat, lon)
        same = hub_points[None, :] == loc_points[:, None]
        mu = np.where(same, dist / FALLBACK_SPEED_KM_PER_S / 60.0, mu)
        return mu, dist <= self.sensing_radius_km

    @functools.cached_property
    def _rows(self) -> dict[Spread, dict[tuple, tuple[list[float], list[float], list[bool]]]]:
        return {}

    def travel_table(self, spread: Spread = Spread.STD) -> dict[tuple[float, float, int],
                                                                tuple[list[float], list[float], list[bool]]]:
        """The rows :meth:`travel_rows` made so far under ``spread``, by location (to be read, not
        written: a location's row may be looked up here first, and made by :meth:`travel_rows`)."""
        rows = self._rows.get(spread)  # per spread: no (location, spread) key made and hashed per location
        if rows is None:
            rows = self._rows[spread] = {}
        return rows

    def forget_rows(self, locations: list[tuple[float, float, int]], spread: Spread = Spread.STD) -> None:
        """Drop these locations' rows under ``spread``, those made: rows nobody reads again (an episode's
        once it is over: no other has its packages' locations) would stay alive in the table, each trial's
        adding to what every later collection of the garbage collector has to go through."""
        rows = self.travel_table(spread)
        for loc in locations:
            rows.pop(loc, None)

    def travel_rows(self, locations: list[tuple[float, float, int]], spread: Spread = Spread.STD
                    ) -> list[tuple[list[float], list[float], list[bool]]]:
        """Per (lat, lon, cell) location: :meth:`mean_travel`'s row (mu from each hub), its
        :func:`~world.travel.inverse_half_width` under ``spread`` and whether each hub senses it;
        remembered per location, since in one process every hub that senses a package asks."""
        rows = self.travel_table(spread)
        try:
            return [rows[loc] for loc in locations]
        except KeyError:
            pass
        if len(rows) > 100_000:
            rows.clear()
        missing = [loc for loc in dict.fromkeys(locations) if loc not in rows]
        mu, in_range = self.mean_travel([m[0] for m in missing], [m[1] for m in missing], [m[2] for m in missing])
        rows.update(zip(missing, zip(mu.tolist(), inverse_half_width(mu, spread).tolist(), in_range.tolist())))
        return [rows[loc] for loc in locations]
