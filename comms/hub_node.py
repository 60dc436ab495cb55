"""``mrta hub``: one hub as a process on Zenoh, a thin shell around :class:`agents.hub.Hub`.

It hears only what the router lets its credentials hear (its own tick reports, the world's round and
commit messages, the observed hubs' status and proposals), feeds the messages to the same ``Hub``
the in-process runner uses, and takes its turn as soon as :meth:`Hub.ready` says everything that turn
reads has arrived. All messages are handled on the one subscriber thread, in arrival order.
"""

from __future__ import annotations

import sys

from agents.hub import Hub
from comms import setup, wire
from comms.acl import hub_role
from comms.node import Node
from world.config import SimulationConfig


class HubNode:
    def __init__(self, node: Node, config: SimulationConfig, hub: int) -> None:
        self.node = node
        self.config = config
        self.hub_id = hub
        self.graph = config.comm_graph()
        self.trial: int | None = None
        self.hub: Hub | None = None
        self.global_view = False
        self.round = 1
        self._early: list[wire.Wire] = []  # messages of a trial not started yet

    def handle(self, key: str, msg: wire.Wire) -> None:
        if isinstance(msg, wire.EpisodeStart):
            self._start(msg)
            return
        if self.hub is None or getattr(msg, "trial", None) != self.trial:
            if self.trial is None or getattr(msg, "trial", -1) > self.trial:
                self._early.append(msg)
            return
        self._dispatch(key, msg)

    def _start(self, msg: wire.EpisodeStart) -> None:
        self.trial = msg.trial
        self.hub = setup.hub(self.config, msg.trial, self.hub_id, graph=self.graph)
        self.global_view = self.hub.policy.global_view
        self.round = 1
        early, self._early = [m for m in self._early if getattr(m, "trial", None) == msg.trial], []
        for m in early:
            self._dispatch("", m)

    def _dispatch(self, key: str, msg: wire.Wire) -> None:
        hub = self.hub
        keys = self.node.keys
        if isinstance(msg, wire.TickReportMsg) and not isinstance(msg, wire.Sensed):
            if msg.hub != self.hub_id:
                self.node.reject(key, f"tick report for hub {msg.hub}")
                return
            report = msg.core()
            status = hub.on_report(report)
            self.round = 1
            if status is not None:
                self.node.publish(keys.status(self.hub_id), wire.HubStatusMsg(
                    trial=self.trial, t=status.t, hub=status.hub, idle=status.idle))
            if self.global_view:
                self.node.publish(keys.sensed(self.hub_id), wire.Sensed.of(self.trial, report))
        elif isinstance(msg, wire.HubStatusMsg):
            hub.on_status(msg.core())
        elif isinstance(msg, wire.ProposalMsg):
            hub.on_proposal(msg.core())
        elif isinstance(msg, wire.RoundMsg):
            if msg.t == hub.t:
                self.round = max(self.round, msg.round)
        elif isinstance(msg, wire.CommitMsg):
            hub.on_commit(msg.core())
            return
        elif isinstance(msg, wire.PlanMsg):
            if msg.hub == self.hub_id and msg.t == hub.t:
                p = hub.adopt(msg.t, msg.choices)
                self.node.publish(keys.proposal(self.hub_id), wire.ProposalMsg.of(
                    self.trial, p._replace(planning_s=msg.planning_s)))
            return
        self._try_turn()

    def _try_turn(self) -> None:
        hub = self.hub
        if self.global_view or hub.last_round >= self.round or not hub.ready(hub.t, self.round):
            return
        proposal = hub.take_turn(hub.t, self.round)
        self.node.publish(self.node.keys.proposal(self.hub_id), wire.ProposalMsg.of(self.trial, proposal))


def main(conf: dict, run: str, config: SimulationConfig, hub: int, stop) -> int:
    node = Node(conf, wire.Keys(run), hub_role(hub))
    try:
        shell = HubNode(node, config, hub)
        node.subscribe(node.keys.all, shell.handle)
        node.announce()
        print(f"hub {hub}: ready", flush=True)
        while not stop.wait(0.2):
            pass
        return 0
    finally:
        rejected = sum(node.rejected.values())
        if rejected:
            print(f"hub {hub}: rejected {rejected} message(s): {dict(node.rejected)}", file=sys.stderr)
        node.close()

