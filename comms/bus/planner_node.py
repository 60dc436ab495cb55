"""``mrta planner``: the fleet planner of a global-view policy (SCoBA) as a process on Zenoh.

The one deliberately centralised role: it hears what every hub senses (``P/hub/*/sensed``: the new
packages in the hub's region and its idle drones), plans for the whole fleet with
:class:`agents.central.CentralPlanner` (what the in-process runner uses), and answers each hub on
``P/planner/to/<h>`` with its drones' dispatches (none to a hub that takes no turn at the tick:
:func:`world.quiet.speaks`). Allowed only under the complete graph.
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
from world.quiet import speaks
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
        trial, planner, planned, committed = None, None, -1, -1
        sensed: dict[int, dict[int, wire.Sensed]] = {}
        while not stop.is_set():
            try:
                key, msg = inbox.get(timeout=0.2)
            except queue.Empty:
                continue
            if isinstance(msg, wire.EpisodeStart):
                trial, planner, planned, committed, sensed = msg.trial, setup.planner(config, msg.trial), -1, -1, {}
            elif isinstance(msg, wire.CommitMsg) and msg.trial == trial:
                committed = max(committed, msg.t)
            elif isinstance(msg, wire.Sensed) and msg.trial == trial and planner is not None:
                # lockstep with the world's clock: a tick not planned yet, at most the world's next one
                # or one early report (the world passes the ticks at which no hub has an idle drone
                # without waiting for this planner, which then plans them behind it, in order)
                if not planned < msg.t <= max(planned, committed) + 2:
                    node.reject(key, f"sensed for tick {msg.t} after planning tick {planned}, "
                                     f"the world's commit of tick {committed}")
                    continue
                if len(set(msg.idle)) != len(msg.idle) or any(not 0 <= d < len(hub_of) or hub_of[d] != msg.hub
                                                              for d in msg.idle):
                    node.reject(key, f"hub {msg.hub} reports drones that are not its own, or one twice")
                    continue
                tick = sensed.setdefault(msg.t, {})
                tick.setdefault(msg.hub, msg)
                if len(tick) == n_hubs:
                    proposals = planner.proposals([tick[h].core() for h in sorted(tick)])
                    # none to a hub that cannot plan: it takes no turn, nobody waits for it; the fleet's
                    # planning time goes with the first that is sent (a step's time is the sum over hubs)
                    spoken = [p for p in proposals if speaks(p.hub, tick[p.hub].quiet, tick[p.hub].absent)]
                    if spoken:
                        spoken[0] = spoken[0]._replace(planning_s=sum(p.planning_s for p in proposals))
                    for p in spoken:
                        node.publish(node.keys.plan(p.hub), wire.PlanMsg(
                            trial=trial, t=p.t, hub=p.hub, choices=p.choices, planning_s=p.planning_s))
                    del sensed[msg.t]
                    planned = msg.t
        return 0
    finally:
        node.close()
