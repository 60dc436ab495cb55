"""``mrta hub``: one hub as a process on Zenoh, a thin shell around :class:`agents.hub.Hub`.

It hears only what the router lets its credentials hear (its own tick reports, each with the previous
tick's commit, the world's round messages, the observed hubs' status and proposals), feeds the
messages to the same ``Hub`` the in-process runner uses, and takes its turn as soon as
:meth:`Hub.ready` says everything that turn reads has arrived. At a tick at which the world says it
cannot plan it takes no turn, and it waits for the proposals of none of the observed hubs its report
names so (:meth:`Hub.told_quiet`). All messages are handled on the one subscriber thread, in arrival
order. Under a graph schedule it publishes on the keys of the tick's period, and the router lets it
hear what the graph in force allows. Messages it may not read yet (of the next trial, or a peer's
ahead of a restarted hub's first report) are held, a few per key, and read when they may be. While
it cannot plan, the world may withhold the reports that would tell it nothing
(:meth:`world.quiet.Quiet.withheld`): its observed hubs' messages of ticks past its next are then
held, a few per key and tick, until a report comes, and those of that tick and the next are read.
"""

from __future__ import annotations

import gc
import sys

import zenoh

from agents import setup
from agents.hub import Hub
from agents.policy import PolicyError
from comms.bus import wire
from comms.bus.acl import hub_role
from comms.bus.node import Node
from world.config import SimulationConfig

EARLY_PER_KEY = 8
"""Messages held per key until the hub may read them (its trial started, its first report arrived);
one that may be read then is at most a round-1 proposal or a status per peer, a start."""


class HubNode:
    def __init__(self, node: Node, config: SimulationConfig, hub: int) -> None:
        self.node = node
        self.config = config
        self.hub_id = hub
        self.graph = config.comm_schedule()
        self.trial: int | None = None
        self.hub: Hub | None = None
        self.global_view = False
        self.round = 1
        self._early: dict[str, list[wire.Wire]] = {}  # key -> messages it may not read yet
        # tick -> key -> observed hubs' messages of a tick past the next, heard while this hub rests
        self._ahead: dict[int, dict[str, list[wire.Wire]]] = {}
        self._last: wire.ProposalMsg | None = None  # this hub's latest proposal, sent again on request

    def handle(self, key: str, msg: wire.Wire) -> None:
        """One validated message, of the kind its key carries (the node checked both)."""
        if isinstance(msg, wire.EpisodeStart):
            self._start(msg.trial)
            return
        trial = getattr(msg, "trial", None)
        if trial is None:
            return
        if isinstance(msg, wire.TickReportMsg) and (self.trial is None or trial > self.trial):
            self._start(trial)  # restarted during a trial: its reports say which
        if self.trial is None or self.hub is None or trial > self.trial or (
                self.hub.t < 0 and isinstance(msg, (wire.HubStatusMsg, wire.ProposalMsg)) and msg.t > 0):
            self._hold(key, msg, trial)  # a later trial's, or a peer ahead of this (restarted) hub's first report
            return
        if trial == self.trial:
            self._dispatch(key, msg, self.hub, trial)

    def _hold(self, key: str, msg: wire.Wire, trial: int) -> None:
        if self.trial is not None and trial > self.trial + 1:
            self.node.reject(key, f"early: trial {trial} during trial {self.trial}")
            return
        self._keep(self._early, key, msg, "messages")

    def _hold_ahead(self, key: str, msg: wire.HubStatusMsg | wire.ProposalMsg) -> None:
        self._keep(self._ahead.setdefault(msg.t, {}), key, msg, "messages of one tick")

    def _keep(self, store: dict[str, list[wire.Wire]], key: str, msg: wire.Wire, what: str) -> None:
        held = store.setdefault(key, [])
        if len(held) >= EARLY_PER_KEY:
            self.node.reject(key, f"early: more than {EARLY_PER_KEY} {what} held on one key")
            return
        held.append(msg)

    def _release(self) -> None:
        """Read again what was held (what still may not be read is held again)."""
        early, self._early = self._early, {}
        for key, msgs in early.items():
            for m in msgs:
                self.handle(key, m)

    def _start(self, trial: int) -> None:
        if trial == self.trial:
            return
        self.trial = trial
        self.hub = setup.hub(self.config, trial, self.hub_id, graph=self.graph)
        self.global_view = self.hub.policy.global_view
        self.round = 1
        self._last = None
        self._ahead = {}
        self._release()

    def _dispatch(self, key: str, msg: wire.Wire, hub: Hub, trial: int) -> None:
        keys = self.node.keys
        if isinstance(msg, wire.TickReportMsg) and not isinstance(msg, wire.Sensed):
            if msg.previous is not None and hub.committed < msg.previous.t:
                hub.on_commit(msg.previous.core())
            if msg.t == hub.t:  # sent again: something was lost on the way, answer again
                self._repeat(hub)
                return
            if msg.t < hub.t:
                return
            first = hub.t < 0
            report = msg.core()
            status = hub.on_report(report)
            hub.told_quiet(report.t, msg.quiet)
            self.round = 1
            if status is not None:
                self.node.publish(keys.status_in(self.hub_id, self._period(status.t)),
                                  wire.HubStatusMsg.of(trial, status))
            if self.global_view:
                self.node.publish(keys.sensed(self.hub_id), wire.Sensed.of(trial, report, quiet=msg.quiet))
            if first and self._early:
                self._release()
            if self._ahead:
                ahead, self._ahead = self._ahead, {}
                for tick in sorted(ahead):
                    if tick >= hub.t:
                        for held_key, held in ahead[tick].items():
                            for m in held:
                                self._dispatch(held_key, m, hub, trial)
        elif isinstance(msg, (wire.HubStatusMsg, wire.ProposalMsg)):
            if msg.t < hub.t:
                return  # a past tick's: read by nobody any more
            if msg.t > hub.t + 1 and not hub.can_plan(hub.t) and msg.t < self.config.horizon:
                self._hold_ahead(key, msg)  # its reports are withheld while it rests: one may come at msg.t
                return
            why = self._wrong_period(key, msg) or (
                hub.on_status(msg.core()) if isinstance(msg, wire.HubStatusMsg) else hub.on_proposal(msg.core()))
            if why is not None:
                self.node.reject(key, why)
                return
        elif isinstance(msg, wire.RoundMsg):
            if msg.t != hub.t:
                return
            hub.excuse(msg.t, msg.absent)
            if msg.round <= hub.last_round:
                self._repeat(hub)
                return
            self.round = max(self.round, msg.round)
        elif isinstance(msg, wire.PlanMsg):
            if msg.t == hub.t:
                p = hub.adopt(msg.t, msg.choices)
                self._publish(wire.ProposalMsg.of(trial, p._replace(planning_s=msg.planning_s)))
            return
        self._try_turn(hub, trial)

    def _period(self, t: int) -> int | None:
        """The period whose keys carry tick t's messages (None: a fixed graph)."""
        return self.graph.period(t) if self.graph.scheduled else None

    def _wrong_period(self, key: str, msg) -> str | None:
        if key and wire.Keys.period_of(key) != self._period(msg.t):
            return f"message of tick {msg.t} on the key of period {wire.Keys.period_of(key)}"
        return None

    def _publish(self, msg: wire.ProposalMsg) -> None:
        self._last = msg
        self.node.publish(self.node.keys.proposal_in(self.hub_id, self._period(msg.t)), msg)

    def _repeat(self, hub: Hub) -> None:
        if self._last is not None and self._last.t == hub.t:
            self.node.publish(self.node.keys.proposal_in(self.hub_id, self._period(self._last.t)), self._last)

    def _try_turn(self, hub: Hub, trial: int) -> None:
        if self.global_view or not hub.speaks or hub.last_round >= self.round or not hub.ready(hub.t, self.round):
            return
        self._publish(wire.ProposalMsg.of(trial, hub.take_turn(hub.t, self.round)))


def main(conf: dict | zenoh.Config, run: str, config: SimulationConfig, hub: int, stop,
         spare: int | None = None) -> int:
    """Until stopped; a policy that fails (:class:`PolicyError`) ends the process with status 2, so
    that the world takes this hub out as it does a dead one."""
    node = Node(conf, wire.Keys(run), hub_role(hub), spare=spare, stop=stop)
    faults: list[PolicyError] = []
    try:
        shell = HubNode(node, config, hub)
        try:
            setup.warm(config, hub)
        except PolicyError:
            pass  # said again, and acted on, at the hub's first real turn

        def handle(key: str, msg: wire.Wire) -> None:
            if faults:
                return
            try:
                shell.handle(key, msg)
            except PolicyError as e:
                faults.append(e)
                stop.set()

        node.subscribe(node.keys.all, handle)
        # what the role built to get here lives as long as the process: frozen out of the garbage
        # collector, whose passes would walk it during the run and again at exit (most of a second
        # of a hub's exit after SIGTERM)
        gc.freeze()
        node.announce()
        print(f"hub {hub}: ready", flush=True)
        while not stop.wait(0.2):
            pass
        if faults:
            print(f"hub {hub}: error: {faults[0]}", file=sys.stderr, flush=True)
            return 2
        return 0
    finally:
        node.close()

