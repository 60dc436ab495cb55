"""The turn schedule's drone orders, drawn one by one or in blocks, are the counter hash's."""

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
    assert schedule._drone_draws  # many drones drew blocks
    few = TurnSchedule(graph, key=0xC0FFEE)
    for t in range(50):
        drones = [3, 9, 27][: 2 + t % 2]
        assert few.drone_order(t, 1, drones) == sorted(drones, key=lambda d: counter_uniform(0xC0FFEE, pack(_DRONE_ORDER, 1, d, t)))
    assert not few._drone_draws  # a few drew one by one
