"""The map's text, made feature by feature from a world's changes, against the map's JSON."""

import json

import pytest

from agents.registry import load_config
from comms.bus import wire
from comms.local import Episode
from world.clock import run_world
from world.viz import MapFeed, MapMirror, _drone, _drone_parts, _package, _package_text, _text, map_geojson


@pytest.mark.parametrize("depots,drones", [(5, 15), (6, 40)])
def test_the_maps_text_is_its_json_at_every_tick(depots, drones):
    """Made again only for the features that may have changed since the step before, it is byte for
    byte the JSON of the whole map at every tick of a trial (drones flying, waiting and back, packages
    in every state, coming and going), also when ticks are left out; quoted, it is that JSON as the
    content of a JSON string, and the message made of it carries that JSON."""
    config = load_config(None, depots=depots, drones=drones, horizon=120)
    for every in (1, 7):
        episode = Episode.build(config, 1)
        world = episode.world
        feed = MapFeed()
        ticks = []

        def on_tick(t):
            if t % every == 0:
                ticks.append((feed(world, t), json.dumps(map_geojson(t, world.drone_positions(float(t)),
                                                                     world.hub_of, world.package_states(t)))))

        run_world(world, episode.transport(), config.horizon, episode.policy.max_rounds, on_tick=on_tick)
        plain = MapMirror(world.hub_locations, world.hub_of, world.tasks)
        quoted = MapMirror(world.hub_locations, world.hub_of, world.tasks, quoted=True)
        for changes, whole in ticks:
            assert plain(changes) == whole
            payload = wire.GeoJSON.payload_quoted(quoted(changes))
            assert payload == ('{"geojson":' + json.dumps(whole) + "}").encode()
            assert wire.GeoJSON.model_validate_json(payload).geojson == whole
        states = {state for _, whole in ticks for f in json.loads(whole)["features"]
                  if (state := f["properties"].get("state"))}
        assert states == {"open", "delivered", "late"} or states == {"open", "delivered"}
        shown = [{f["properties"]["name"] for f in json.loads(whole)["features"]} for _, whole in ticks]
        assert any(a - b for a, b in zip(shown, shown[1:])), "no package ever left the map"


@pytest.mark.parametrize("lat,lon", [(37.7749, -122.4194), (37.0, -122.0), (37.123456789, -0.000001), (-0.0, 1e-7)])
def test_a_points_text_from_its_parts_is_its_json(lat, lon):
    from world.tasks import Task

    assert _text(_drone_parts(12, 3), lat, lon) == json.dumps(_drone(12, lat, lon, 3))
    k = Task(id=7, reveal=0, start=0.0, deadline=5.0, lat=lat, lon=lon, cell=0)
    for state in ("open", "delivered", "late"):
        assert _package_text(k, state) == json.dumps(_package(k, state))


def test_a_package_gone_from_the_map_returns_with_a_delivery():
    """Whatever the world's physics allow, the mirror follows its changes: a late package gone from
    the map comes back with a delivery still to come (open), then goes as delivered."""
    from world.tasks import Task
    from world.viz import RECENT, MapChanges
    from world.world import package_states

    tasks = [Task(id=0, reveal=0, start=0.0, deadline=5.0, lat=37.78, lon=-122.41, cell=0),
             Task(id=1, reveal=2, start=2.0, deadline=60.0, lat=37.77, lon=-122.42, cell=1)]
    hubs, hub_of = [(37.8, -122.4)], [1]
    mirror = MapMirror(hubs, hub_of, tasks)
    completed = {}
    late_gone = int(5 + RECENT) + 2
    for t in range(late_gone + 6):
        deliveries = [(0, (0, late_gone + 3.0))] if t == late_gone else []
        completed.update(deliveries)
        whole = json.dumps(map_geojson(t, hubs, hub_of, package_states(tasks, completed, t)))
        assert mirror(MapChanges(t, [], deliveries)) == whole
        names = {f["properties"]["name"] for f in json.loads(whole)["features"]}
        assert ("package 0" in names) == (t < late_gone - 1 or late_gone <= t < late_gone + 3)
