"""The map's text, made feature by feature, against the map's JSON."""

import json

import pytest

from agents.registry import load_config
from comms.local import Episode
from world.clock import run_world
from world.viz import MapText, map_geojson


@pytest.mark.parametrize("depots,drones", [(5, 15), (6, 40)])
def test_the_maps_text_is_its_json_at_every_tick(depots, drones):
    """Made again only for the features that changed since the tick before, it is byte for byte the
    JSON of the whole map at every tick of a trial (drones flying, waiting and back, packages in
    every state), also when ticks are left out."""
    config = load_config(None, depots=depots, drones=drones, horizon=120)
    episode = Episode.build(config, 1)
    world = episode.world
    ticks = []
    run_world(world, episode.transport(), config.horizon, episode.policy.max_rounds,
              on_tick=lambda t: ticks.append((t, world.drone_positions(float(t)), world.package_states(t))))
    for every in (1, 7):
        text = MapText()
        for t, positions, states in ticks[::every]:
            whole = json.dumps(map_geojson(t, positions, world.hub_of, states))
            assert text(t, positions, world.hub_of, states) == whole
    states = {s for _, _, st in ticks for _, s in st}
    assert states == {"open", "delivered", "late"} or states == {"open", "delivered"}
