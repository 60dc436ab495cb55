"""A hub: the local planner of its drones, fed only by the messages it is allowed to hear.

The same object runs in the in-process runner and in a hub process on Zenoh: it consumes
:mod:`comms.messages` and produces them, and never sees the world's state or an unobserved hub.
"""

from __future__ import annotations

import numpy as np
import networkx as nx

from agents.infoset import Columns, TaskBook
from agents.policy import IDLE, HubView, Policy
from comms.messages import Commit, HubStatus, Proposal, TickReport
from comms.protocol import TurnSchedule
from world.scenario import Scenario
from world.travel import Spread

_NO_DRONES = np.zeros(0, dtype=int)


def _no_rows(k: int) -> np.ndarray:
    return np.zeros((0, k))


class Hub:
    def __init__(self, hub: int, scenario: Scenario, graph: nx.DiGraph, policy: Policy,
                 schedule: TurnSchedule, spread: Spread) -> None:
        self.hub = hub
        self.observed = frozenset(graph.successors(hub))
        self.policy = policy
        self._schedule = schedule
        self._book = TaskBook(scenario, spread)
        self._t = -1
        self._idle: tuple[int, ...] = ()
        # Peers' messages of a tick may arrive before this hub's own report of that tick: keyed by tick.
        self._peer_idle: dict[int, dict[int, tuple[int, ...]]] = {}
        self._peer_proposals: dict[int, dict[int, tuple[tuple[int, int], ...]]] = {}
        self._choice: dict[int, int] = {}
        self._cols: Columns | None = None

    def on_report(self, report: TickReport) -> HubStatus:
        self._t = report.t
        self._idle = report.idle
        for book in (self._peer_idle, self._peer_proposals):
            for stale in [t for t in book if t < report.t]:
                del book[stale]
        self._choice = {}
        self._book.add(report.new_tasks)
        self._cols = None
        return HubStatus(t=report.t, hub=self.hub, idle=report.idle)

    def on_status(self, status: HubStatus) -> None:
        if status.hub in self.observed and status.t >= self._t:
            self._peer_idle.setdefault(status.t, {})[status.hub] = status.idle

    def on_proposal(self, proposal: Proposal) -> None:
        if proposal.hub in self.observed and proposal.t >= self._t:
            self._peer_proposals.setdefault(proposal.t, {})[proposal.hub] = proposal.choices

    @property
    def _proposals(self) -> dict[int, tuple[tuple[int, int], ...]]:
        return self._peer_proposals.get(self._t, {})

    def on_commit(self, commit: Commit) -> tuple[tuple[int, int], ...]:
        """The tick's decisions become past actions: their packages leave K' for good."""
        mine = tuple(sorted(self._choice.items()))
        self._book.mark_attempted(
            [task for _, task in mine] + [task for choices in self._proposals.values() for _, task in choices]
        )
        return mine

    def _view(self, t: int, r: int, drones: list[int], cols: Columns) -> HubView:
        k = len(cols.tasks)
        claim_best = np.zeros(k)
        claim_fail = np.ones(k)
        for peer, choices in self._proposals.items():
            for _, task in choices:
                c = cols.index.get(task)
                if c is not None:
                    p = cols.p[c, peer - 1]
                    if p > claim_best[c]:
                        claim_best[c] = p
                    claim_fail[c] *= 1.0 - p
        pending_drones, pending = _NO_DRONES, _no_rows(k)
        if r == 1 and self.policy.plans_for_peers:
            order = self._schedule.hub_order(t, 1)
            later = [h for h in order[order.index(self.hub) + 1:] if h in self.observed]
            peer_idle = self._peer_idle.get(t, {})
            rows = [(d, h) for h in later for d in peer_idle.get(h, ())]
            if rows:
                pending_drones = np.array([d for d, _ in rows])
                hubs = np.array([h - 1 for _, h in rows])
                pending = (cols.p[:, hubs] * cols.in_range[:, hubs]).T
        index = cols.index
        return HubView(
            t=t,
            drones=np.array(drones),
            tasks=cols.tasks,
            starts=cols.starts,
            deadlines=cols.deadlines,
            travel=np.repeat(cols.mu[None, :, self.hub - 1], len(drones), axis=0),
            p=np.repeat(cols.p[None, :, self.hub - 1], len(drones), axis=0),
            current=np.array([index.get(self._choice.get(d, -1), IDLE) for d in drones]),
            claim_best=claim_best,
            claim_fail=claim_fail,
            pending_drones=pending_drones,
            pending=pending,
        )

    def take_turn(self, t: int, r: int) -> Proposal:
        """This hub's turn in round r: its idle drones respond; returns the proposal to publish."""
        if not self._idle:
            return Proposal(t=t, round=r, hub=self.hub, choices=(), changed=False)
        cols = self._cols
        if cols is None:
            cols = self._cols = self._book.columns(t)
        if not len(cols.tasks):
            return Proposal(t=t, round=r, hub=self.hub, choices=(), changed=False)
        drones = self._schedule.drone_order(t, r, self._idle)
        view = self._view(t, r, drones, cols)
        x = self.policy.respond(view)
        new = {d: int(view.tasks[c]) for d, c in zip(drones, x) if c != IDLE}
        changed = new != self._choice
        self._choice = new
        return Proposal(t=t, round=r, hub=self.hub, choices=tuple(sorted(new.items())), changed=changed)
