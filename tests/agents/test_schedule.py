"""The turn schedule's drone orders are the counter hash's."""

import numpy as np

from agents.registry import load_config
from agents.schedule import _DRONE_ORDER, TurnSchedule
from world.streams import counter_uniform, pack


def test_drone_orders_of_every_round_are_the_counter_hash():
    graph = load_config().comm_graph()
    schedule = TurnSchedule(graph, key=0xC0FFEE)
    rng = np.random.default_rng(1)
    for _ in range(400):  # ticks and rounds in no particular order, drones beyond the first width too
        t, r = int(rng.integers(0, 600)), int(rng.integers(1, 6))
        drones = sorted(rng.choice(40, int(rng.integers(2, 8)), replace=False).tolist())
        by_hash = sorted(drones, key=lambda d: counter_uniform(0xC0FFEE, pack(_DRONE_ORDER, r, d, t)))
        assert schedule.drone_order(t, r, drones) == by_hash
