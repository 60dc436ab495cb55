"""``mrta planner``: the fleet planner of a global-view policy (SCoBA) as a process on Zenoh.

The one deliberately centralised role: it hears what every hub senses (``P/hub/*/sensed``: the new
packages in the hub's region and its idle drones), plans for the whole fleet with
:class:`agents.central.CentralPlanner` (what the in-process runner uses), and answers each hub on
``P/planner/to/<h>`` with its drones' dispatches. Allowed only under the complete graph.
"""

from __future__ import annotations

import gc
import queue

import zenoh

from agents import setup
from comms.bus import wire
from comms.bus.acl import PLANNER
from comms.bus.node import Node
from world.config import SimulationConfig
from world.world import drone_hubs


def main(conf: dict | zenoh.Config, run: str, config: SimulationConfig, stop, spare: int | None = None) -> int:
    node = Node(conf, wire.Keys(run), PLANNER, spare=spare, stop=stop)
    inbox: queue.Queue[tuple[str, wire.Wire]] = queue.Queue()
    n_hubs = config.depots
    hub_of = drone_hubs(config.drones, n_hubs)
    try:
        node.subscribe(node.keys.all, lambda key, msg: inbox.put((key, msg)))
        gc.freeze()  # as a hub does once it is set up (comms.bus.hub_node.main)
        node.announce()
        print("planner: ready", flush=True)
        trial, planner, planned = None, None, -1
        sensed: dict[int, dict[int, wire.Sensed]] = {}
        while not stop.is_set():
            try:
                key, msg = inbox.get(timeout=0.2)
            except queue.Empty:
                continue
            if isinstance(msg, wire.EpisodeStart):
                trial, planner, planned, sensed = msg.trial, setup.planner(config, msg.trial), -1, {}
            elif isinstance(msg, wire.Sensed) and msg.trial == trial and planner is not None:
                if not planned < msg.t <= planned + 2:  # lockstep: the next tick, or one early report
                    node.reject(key, f"sensed for tick {msg.t} after planning tick {planned}")
                    continue
                if len(set(msg.idle)) != len(msg.idle) or any(not 0 <= d < len(hub_of) or hub_of[d] != msg.hub
                                                              for d in msg.idle):
                    node.reject(key, f"hub {msg.hub} reports drones that are not its own, or one twice")
                    continue
                tick = sensed.setdefault(msg.t, {})
                tick.setdefault(msg.hub, msg)
                if len(tick) == n_hubs:
                    for p in planner.proposals([tick[h].core() for h in sorted(tick)]):
                        node.publish(node.keys.plan(p.hub), wire.PlanMsg(
                            trial=trial, t=p.t, hub=p.hub, choices=p.choices, planning_s=p.planning_s))
                    del sensed[msg.t]
                    planned = msg.t
        return 0
    finally:
        node.close()
