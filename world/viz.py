"""Map-ready pictures of an episode as GeoJSON (what Foxglove's Map panel draws): hubs with their
sensing circles, drones where they are, packages coloured by state."""

from __future__ import annotations

import functools
import heapq
import json
import math
from collections.abc import Sequence
from json.encoder import encode_basestring_ascii
from typing import NamedTuple

import numpy as np

from world.scenario import EARTH_RADIUS_KM
from world.tasks import Task
from world.world import Flight, World, drone_position, package_state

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


def _feature(coordinates: list, colour: str, **props) -> dict:
    return {"type": "Feature", "geometry": {"type": "Point", "coordinates": coordinates},
            "properties": {**props, "style": {"color": colour}}}


def _point(lat: float, lon: float, colour: str, **props) -> dict:
    return _feature([round(lon, 5), round(lat, 5)], colour, **props)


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


_LON, _LAT, _NAME = "@@lon@@", "@@lat@@", "@@name@@"


@functools.cache
def _template(colour: str, prop: str, value: object) -> tuple[str, str, str, str]:
    """The JSON of a point of ``colour`` with a name and ``prop``, cut around its longitude, its
    latitude and its name."""
    text = json.dumps(_feature([_LON, _LAT], colour, name=_NAME, **{prop: value}))
    head, text = text.split(json.dumps(_LON))
    middle, text = text.split(json.dumps(_LAT))
    named, tail = text.split(json.dumps(_NAME))
    return head, middle, named, tail


def _parts(template: tuple[str, str, str, str], name: str) -> tuple[str, str, str]:
    """A named point's JSON around its longitude and its latitude."""
    head, middle, named, tail = template
    return head, middle, named + encode_basestring_ascii(name) + tail


def _text(parts: tuple[str, str, str], lat: float, lon: float) -> str:
    """A point's JSON (``json.dumps(_point(lat, lon, ...))``) from its parts, in a third of the time."""
    return parts[0] + float.__repr__(round(lon, 5)) + parts[1] + float.__repr__(round(lat, 5)) + parts[2]


def _drone_parts(d: int, hub: int) -> tuple[str, str, str]:
    return _parts(_template(COLOURS["drone"], "hub", hub), f"drone {d}")


def _package_text(k: Task, state: str) -> str:
    return _text(_parts(_template(COLOURS[state], "state", state), f"package {k.id}"), k.lat, k.lon)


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
    """The map's text of one world step after step, ``json.dumps(map_geojson(...))`` of the world then,
    from its hubs and packages and the changes its :class:`MapFeed` gives. A step makes again only the
    features that may have changed: the drones in flight, and the packages due a look (revealed, or
    delivered, at the step; or at the step where their state or presence on the map may change, which
    :func:`_next_look` foresees). ``quoted``: the text as the content of a JSON string (each feature
    quoted once, when it is made), ready to be a message's field."""

    def __init__(self, hubs: list[tuple[float, float]], hub_of: list[int], tasks: list[Task],
                 quoted: bool = False) -> None:
        self._quote = (lambda text: encode_basestring_ascii(text)[1:-1]) if quoted else (lambda text: text)
        self._homes = [hubs[h - 1] for h in hub_of]
        self._tasks = tasks
        self._flying: dict[int, Flight] = {}
        self._at = list(self._homes)
        # each drone's text around its coordinates, quoted (no coordinate needs quoting)
        quote = self._quote
        self._parts = [(quote(a), quote(b), quote(c)) for a, b, c in (_drone_parts(d, h) for d, h in enumerate(hub_of))]
        self._drones = [_text(parts, lat, lon) for parts, (lat, lon) in zip(self._parts, self._at)]
        self._completed: dict[int, tuple[int, float]] = {}
        self._unrevealed = sorted(range(len(tasks)), key=lambda k: tasks[k].reveal, reverse=True)
        self._due: list[tuple[int, int]] = []  # heap of (step, package): when to look at it again
        self._look: dict[int, int] = {}  # package -> the step of its one valid entry in the heap
        self._shown: dict[int, tuple[str, str]] = {}  # package -> (state, feature's text), in package order
        self._head = self._quote('{"type": "FeatureCollection", "features": [')
        self._tail = self._quote("]}")

    def _look_at(self, k: int, t: int) -> None:
        if self._look.get(k, t + 1) > t:
            self._look[k] = t
            heapq.heappush(self._due, (t, k))

    def __call__(self, changes: MapChanges) -> str:
        t = changes.t
        time = float(t)
        tasks, quote = self._tasks, self._quote
        self._flying.update(changes.flights)
        for k, delivery in changes.deliveries:
            self._completed[k] = delivery
            self._look_at(k, t)
        unrevealed = self._unrevealed
        while unrevealed and tasks[unrevealed[-1]].reveal <= t:
            self._look_at(unrevealed.pop(), t)
        for d, f in list(self._flying.items()):
            at = drone_position(self._homes[d], tasks[f.task], f, time)
            if at != self._at[d]:
                self._at[d] = at
                self._drones[d] = _text(self._parts[d], *at)
            if time >= f.back:
                del self._flying[d]
        shown, due, look = self._shown, self._due, self._look
        added = False
        while due and due[0][0] <= t:
            step, k = heapq.heappop(due)
            if look.get(k) != step:
                continue  # looked at sooner since
            del look[k]
            task, done = tasks[k], self._completed.get(k)
            state = package_state(task, done, t)
            if _shown(task, state, t):
                before = shown.get(k)
                if before is None or before[0] != state:
                    added = added or before is None
                    shown[k] = (state, quote(_package_text(task, state)))
                self._look_at(k, _next_look(task, done, t))
            else:
                shown.pop(k, None)  # until a delivery, if ever
        if added and list(shown) != sorted(shown):
            self._shown = dict(sorted(shown.items()))
        return self._head + ", ".join(self._drones + [text for _, text in self._shown.values()]) + self._tail


def _next_look(k: Task, done: tuple[int, float] | None, t: int) -> int:
    """A step after t no later than the first at which a package on the map at t may change state or
    leave the map, if no delivery comes (its deadline passes, its delivery's time comes, the minutes it
    stays after its end are over); the next step if none of them is after t (float rounding)."""
    steps = [math.floor(k.deadline) + 1, math.floor(k.deadline + RECENT)]
    if done is not None:
        steps.append(math.ceil(done[1]))
    return min([s for s in steps if s > t], default=t + 1)
