"""Map-ready pictures of an episode as GeoJSON (what Foxglove's Map panel draws): hubs with their
sensing circles, drones where they are, packages coloured by state."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from world.scenario import EARTH_RADIUS_KM
from world.tasks import Task
from world.world import Flight, World, drone_positions, package_states

RECENT = 15.0
"""Minutes an ended package stays on the map."""
COLOURS = {"open": "#1f77b4", "delivered": "#2ca02c", "late": "#d62728", "hub": "#444444", "drone": "#ff7f0e"}


def circle(lat: float, lon: float, radius_km: float, vertices: int = 48) -> list[list[float]]:
    """A closed ring of [lon, lat] points (GeoJSON order) at ``radius_km`` around a point."""
    dlat = math.degrees(radius_km / EARTH_RADIUS_KM)
    dlon = dlat / math.cos(math.radians(lat))
    ring = [[lon + dlon * math.cos(a), lat + dlat * math.sin(a)]
            for a in np.linspace(0, 2 * math.pi, vertices, endpoint=False)]
    return ring + [ring[0]]


def _point(lat: float, lon: float, colour: str, **props) -> dict:
    return {"type": "Feature", "geometry": {"type": "Point", "coordinates": [round(lon, 5), round(lat, 5)]},
            "properties": {**props, "style": {"color": colour}}}


def hubs_geojson(hubs: np.ndarray, radius_km: float) -> dict:
    features = []
    for h, (lat, lon) in enumerate(hubs, 1):
        features.append(_point(lat, lon, COLOURS["hub"], name=f"hub {h}"))
        features.append({"type": "Feature",
                         "geometry": {"type": "Polygon", "coordinates": [circle(lat, lon, radius_km)]},
                         "properties": {"name": f"hub {h} sensing region",
                                        "style": {"color": COLOURS["hub"], "opacity": 0.2}}})
    return {"type": "FeatureCollection", "features": features}


def _drone(d: int, lat: float, lon: float, hub: int) -> dict:
    return _point(lat, lon, COLOURS["drone"], name=f"drone {d}", hub=hub)


def _package(k: Task, state: str) -> dict:
    return _point(k.lat, k.lon, COLOURS[state], name=f"package {k.id}", state=state)


def _shown(k: Task, state: str, t: int) -> bool:
    """Whether a package is on the map at step t: open, or ended in the last ``RECENT`` minutes."""
    return state == "open" or k.deadline >= t - RECENT


def map_geojson(t: int, positions: Sequence[tuple[float, float]], hub_of: list[int],
                states: list[tuple[Task, str]]) -> dict:
    """Drones, and packages open or ended in the last ``RECENT`` minutes, at step t, from what the
    map reads of the world then (:meth:`World.drone_positions`, :meth:`World.package_states`)."""
    features = [_drone(d, lat, lon, hub_of[d]) for d, (lat, lon) in enumerate(positions)]
    features += [_package(k, state) for k, state in states if _shown(k, state, t)]
    return {"type": "FeatureCollection", "features": features}


class MapText:
    """``json.dumps(map_geojson(...))`` tick after tick, a feature's text made again only when the
    feature changed since the tick before (most drones wait at their hub, a package keeps its state
    for many ticks): the JSON of a list is its items' JSON joined by ", "."""

    def __init__(self) -> None:
        self._drones: dict[tuple[int, float, float, int], str] = {}
        self._packages: dict[tuple[int, str], str] = {}

    def __call__(self, t: int, positions: Sequence[tuple[float, float]], hub_of: list[int],
                 states: list[tuple[Task, str]]) -> str:
        drones, packages = self._drones, self._packages
        now: dict[tuple[int, float, float, int], str] = {}
        features = []
        for d, (lat, lon) in enumerate(positions):
            key = (d, lat, lon, hub_of[d])
            text = drones.get(key)
            if text is None:
                text = json.dumps(_drone(*key))
            now[key] = text
            features.append(text)
        self._drones = now
        for k, state in states:
            if _shown(k, state, t):
                text = packages.get((k.id, state))
                if text is None:
                    text = packages[k.id, state] = json.dumps(_package(k, state))
                features.append(text)
        return '{"type": "FeatureCollection", "features": [' + ", ".join(features) + "]}"


class MapChanges(NamedTuple):
    """What changed in what the map reads of a world up to step t: the flights begun and the
    deliveries resolved since the changes before."""

    t: int
    flights: list[tuple[int, Flight]]  # (drone, its new last flight)
    deliveries: list[tuple[int, tuple[int, float]]]  # (package, (drone, time))


class MapFeed:
    """The changes of one world tick by tick, a few small tuples each: all that a :class:`MapMirror`
    in another process needs to draw the world's map (a flight is a new tuple at each dispatch)."""

    def __init__(self) -> None:
        self._flights: dict[int, Flight] = {}
        self._deliveries = 0

    def __call__(self, world: World, t: int) -> MapChanges:
        sent = self._flights
        flights = [(d, f) for d, f in world.flights.items() if sent.get(d) is not f]
        sent.update(flights)
        deliveries = world.deliveries_since(self._deliveries)
        self._deliveries += len(deliveries)
        return MapChanges(t, flights, deliveries)


class MapMirror:
    """The map's text of one world, step after step, from its packages and hubs and the changes its
    :class:`MapFeed` gives: the text :class:`MapText` makes from the world itself."""

    def __init__(self, hubs: list[tuple[float, float]], hub_of: list[int], tasks: list[Task]) -> None:
        self._hubs = hubs
        self._hub_of = hub_of
        self._tasks = tasks
        self._flights: dict[int, Flight] = {}
        self._completed: dict[int, tuple[int, float]] = {}
        self._text = MapText()

    def __call__(self, changes: MapChanges) -> str:
        t = changes.t
        self._flights.update(changes.flights)
        self._completed.update(changes.deliveries)
        return self._text(t, drone_positions(self._hubs, self._hub_of, self._tasks, self._flights, float(t)),
                          self._hub_of, package_states(self._tasks, self._completed, t))
