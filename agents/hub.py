"""A hub: the local planner of its drones, fed only by the messages it is allowed to hear.

The same object runs in the in-process runner and in a hub process on Zenoh: it consumes
:mod:`world.messages` and produces them, and never sees the world's state or an unobserved hub.

Which proposal of an observed hub g a turn reads is fixed by the turn protocol, not by arrival
order: in round r, g's round-r proposal if g comes before this hub in round r's order, else g's
round-(r-1) proposal (none in round 1). :meth:`Hub.ready` says whether those have arrived, so a hub
process can act as soon as it may and the result is the sequential one.

Whom it observes is the graph in force at the tick (:mod:`world.comm_schedule`): a message of an
observed hub counts if that hub is observed at the message's tick; packages it learned were attempted
under an earlier graph stay attempted.

A peer's message is possible or refused (:meth:`Hub.on_proposal` says why): distinct drones of that
peer, no more than it has, this tick or the next (a peer may have its report first), a round the
policy takes. What a hub forgets as attempted comes only from the world's report (the packages the
world dispatched drones to), so that no proposal, missing, late or forged, decides it.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import networkx as nx
import numpy as np

from agents.infoset import Columns, TaskBook, read_only
from agents.policy import IDLE, LIST_PAIRS, HubView, Policy, ViewLists
from agents.schedule import TurnSchedule
from agents.ties import TieRule
from world.comm_schedule import CommSchedule
from world.messages import Commit, HubStatus, Proposal, TickReport
from world.quiet import speaks
from world.scenario import Scenario
from world.travel import Spread

_NO_DRONES = np.zeros(0, dtype=int)
_ALL_IDLE: dict[int, np.ndarray] = {}  # n -> read-only (n,) IDLE
_BLANK: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}  # k -> read-only zeros(k), ones(k), zeros((0, k))
_NOBODY: frozenset[int] = frozenset()
_NO_TURN = object()  # the claims of a turn not taken yet this tick (equal to no claims)
_tuple = tuple.__new__  # Proposal and ViewLists with the fields in order: a third of their constructors' cost
Choices = tuple[tuple[int, int], ...]


class Hub:
    def __init__(self, hub: int, scenario: Scenario, graph: nx.DiGraph | CommSchedule, policy: Policy,
                 schedule: TurnSchedule, spread: Spread, ties: TieRule = TieRule(),
                 absolute_deadline: bool = False, *, hub_of: Sequence[int]) -> None:
        """``hub_of``: each drone's hub (drone 0, 1, ...)."""
        self.hub = hub
        self._comm = CommSchedule.of(graph)
        self._scheduled = self._comm.scheduled
        self._period = 0
        self.observed = self._comm.observed(hub, 0)
        fleets: dict[int, list[int]] = {}
        for d, g in enumerate(hub_of):
            fleets.setdefault(g, []).append(d)
        self._fleets = {g: frozenset(drones) for g, drones in fleets.items()}
        self._peers = tuple(sorted(self.observed))  # the order in which a turn reads their proposals
        self.policy = policy
        self._respond_lists = getattr(policy, "respond_lists", None)
        self._list_pairs = getattr(policy, "list_pairs", LIST_PAIRS)
        self._settles = getattr(policy, "settles", False) is True
        self._schedule = schedule
        self._book = TaskBook(scenario, spread, ties, absolute_deadline)
        self.t = -1
        self._idle: tuple[int, ...] = ()
        # Peers' messages of a tick may arrive before this hub's own report of that tick: keyed by tick.
        self._peer_idle: dict[int, dict[int, tuple[int, ...]]] = {}
        self._peer_proposals: dict[int, dict[tuple[int, int], Choices]] = {}  # t -> (hub, round) -> choices
        self._choice: dict[int, int] = {}
        self._last_claims: object = _NO_TURN  # what this tick's last turn read (a policy that settles)
        self._proposed: Choices = ()  # and what it proposed
        self._cols: Columns | None = None
        self._hub_columns: dict[int, np.ndarray] = {}  # n -> read-only (n,) of this hub
        self._plannable: bool | None = None  # whether this tick has an idle drone and an available package
        self._absent: frozenset[int] = frozenset()  # observed hubs out of this tick (dead or silent)
        self._quiet: frozenset[int] = frozenset()  # observed hubs that cannot plan this tick: no proposal
        self.last_round = 0  # the last round this hub took its turn in, this tick
        self.speaks = True  # whether it takes turns this tick (:meth:`told_quiet`)
        self.committed = -1  # the last tick whose commit this hub applied

    def on_report(self, report: TickReport) -> HubStatus | None:
        """Take the tick's report (:meth:`take_report`); returns the status to publish to observers
        (:meth:`status`)."""
        self.take_report(report)
        return self.status(report)

    def take_report(self, report: TickReport) -> bool:
        """Take the tick's report; whether this hub can plan at its tick (:meth:`can_plan`)."""
        self.t = report.t
        if self._scheduled and self._comm.period(report.t) != self._period:
            self._period = self._comm.period(report.t)
            self.observed = self._comm.observed(self.hub, self._period)
            self._peers = tuple(sorted(self.observed))
        self._idle = report.idle
        if self._peer_idle or self._peer_proposals:
            for book in (self._peer_idle, self._peer_proposals):
                for stale in [t for t in book if t < report.t]:
                    del book[stale]
        self._choice = {}
        self._last_claims = _NO_TURN
        if report.new_tasks:
            self._book.add(report.new_tasks)
        if report.attempted:
            self._book.mark_attempted(report.attempted)
        self._absent = frozenset(report.absent) if report.absent else _NOBODY
        self._cols = None
        self._quiet = _NOBODY
        self.last_round = 0
        self.speaks = True
        # what the tick's turns will find: nothing changes what the hub holds until the next report
        self._plannable = plannable = bool(report.idle) and self._book.available(report.t)
        return plannable

    def status(self, report: TickReport) -> HubStatus | None:
        """The status to publish with this report, if the policy reads statuses (only one that plans
        for peers does: the others would only pay for the messages)."""
        if not self.policy.plans_for_peers:
            return None
        return HubStatus(t=report.t, hub=self.hub, idle=report.idle)

    def at_rest(self, report: TickReport) -> bool:
        """Whether taking this report would change nothing this hub does: it could not plan at its
        last report, and this one brings no package, no absence, the same idle drones and attempts
        only on packages it does not hold (a package is reported at its reveal, before any drone can
        be sent to it, so none of those is reported to it again, but in a resync that names its
        attempts too). What it knows only expires as time passes, so it still cannot plan: its turns
        are empty and what it would hear it would never read (a transport may leave such a tick
        out; the in-process one does, a hub process takes every report)."""
        return (self._plannable is False and not report.new_tasks and report.idle == self._idle and not report.absent
                and not (report.attempted and self._book.holds_any(report.attempted)))

    def observed_at(self, t: int) -> frozenset[int]:
        """The hubs this hub observes at tick t (the graph in force then)."""
        if t == self.t or not self._comm.scheduled:
            return self.observed
        return self._comm.observed(self.hub, self._comm.period(t))

    def _impossible(self, hub: int, t: int, drones) -> str | None:
        """Why a peer's message cannot be what that peer may say now (None: it can)."""
        fleet = self._fleets.get(hub)
        if fleet is None or hub not in (self.observed if t == self.t else self.observed_at(t)):
            return f"hub {hub} is not observed by hub {self.hub} at tick {t}"
        if not self.t <= t <= self.t + 1:
            return f"hub {hub}'s message for tick {t} during tick {self.t}"
        if len(drones) > len(fleet) or len(set(drones)) != len(drones) or not fleet.issuperset(drones):
            return f"hub {hub} speaks for drones that are not its own, or for one twice"
        return None

    def on_status(self, status: HubStatus) -> str | None:
        """Take an observed hub's status; returns why it was refused, if it was."""
        why = self._impossible(status.hub, status.t, status.idle)
        if why is None:
            self.hear_idle(status.t, {status.hub: status.idle})
        return why

    def hear_idle(self, t: int, idle: dict[int, tuple[int, ...]]) -> None:
        """Observed hubs' idle drones at tick t as their statuses say (a hub's first status counts; the
        dict may become the hub's own), without :meth:`on_status`'s check: for statuses made in this
        process by observed hubs from the world's reports, possible by construction."""
        known = self._peer_idle.get(t)
        if known is None:
            self._peer_idle[t] = idle
        else:
            for hub, drones in idle.items():
                known.setdefault(hub, drones)

    def on_proposal(self, proposal: Proposal) -> str | None:
        """Take an observed hub's proposal; returns why it was refused, if it was. The first one of a
        (hub, round) counts (as for the world): a copy sent again, or a replay, changes nothing."""
        why = self._impossible(proposal.hub, proposal.t, [d for d, _ in proposal.choices])
        if why is None and not 1 <= proposal.round <= self.policy.max_rounds:
            why = f"hub {proposal.hub}'s round {proposal.round} is not one of the policy's 1..{self.policy.max_rounds}"
        if why is None:
            self.hear_proposal(proposal)
        return why

    def hear_proposal(self, proposal: Proposal) -> None:
        """Take an observed hub's proposal without :meth:`on_proposal`'s checks: for a proposal made in
        this process by an observed hub's turn of this tick (or the fleet planner's for its drones),
        possible by construction."""
        self._peer_proposals.setdefault(proposal.t, {}).setdefault((proposal.hub, proposal.round), proposal.choices)

    def on_commit(self, commit: Commit) -> None:
        """The tick is over: its peers' proposals are read no more (the next report says which
        packages the world dispatched drones to)."""
        t = commit.t
        if self._peer_proposals:
            self._peer_proposals.pop(t, None)
        if self._peer_idle:
            self._peer_idle.pop(t, None)
        if t > self.committed:
            self.committed = t

    def excuse(self, t: int, absent) -> None:
        """Hubs that will not propose again this tick: no turn waits for them, none reads them."""
        if t == self.t:
            self._absent = self._absent | frozenset(absent)

    def told_quiet(self, t: int, quiet) -> None:
        """The world's word that these hubs (this one perhaps among them) cannot plan at tick t: no
        idle drone, or no package they know open and not attempted. Their proposals would be empty in
        every round, so they take no turn and no turn waits for them (a peer's status, and its idle
        drones for a policy that plans for peers, still count); a hub the world counts out takes its
        turns all the same, to be heard alive and let back in."""
        if t == self.t:
            self._quiet = frozenset(quiet) - {self.hub}
            self.speaks = speaks(self.hub, quiet, self._absent)

    def _read(self, t: int, r: int) -> dict[int, tuple[int, int]]:
        """For each observed hub, which (hub, round) proposal this turn reads (absent or quiet: none)."""
        _, place = self._schedule.positions(t, r)
        me = place[self.hub]
        absent, quiet = self._absent, self._quiet
        reads = {}
        for g in self._peers:
            if g in absent or g in quiet:
                continue
            if place[g] < me:
                reads[g] = (g, r)
            elif r > 1:
                reads[g] = (g, r - 1)
        return reads

    def ready(self, t: int, r: int) -> bool:
        """Whether everything round r's turn reads has arrived: its report, the proposals it reads,
        and (for a policy that plans for peers) the observed hubs' statuses."""
        if self.t != t or t < 0:  # t < 0: no report yet (a peer's first proposal can come before it)
            return False
        if not self.can_plan(t):
            return True  # its proposal is empty whatever the others chose: no need to wait for them
        if self.policy.plans_for_peers and not (self.observed - self._absent) <= set(self._peer_idle.get(t, {})):
            return False
        proposals = self._peer_proposals.get(t, {})
        return all(key in proposals for key in self._read(t, r).values())

    def _columns(self, t: int) -> Columns:
        if self._cols is None:
            self._cols = self._book.columns(t)
            self._rows: dict[int, np.ndarray] = {}  # n -> read-only (n, K) p, shared by this tick's views
        return self._cols

    def can_plan(self, t: int) -> bool:
        """Whether this hub has an idle drone and an available package this tick (its last report's)."""
        return self._plannable is True

    def _claims(self, t: int, r: int, cols: Columns) -> tuple[list[float], list[float]] | None:
        """The best p and the joint failure per package of the observed hubs' choices this turn reads
        (None: no package is chosen), hub by hub in order. The proposals at hand are read, not the
        observed hubs (in a turn most have nothing to read): those of round r of a hub that comes
        before this one, and of round r - 1 of the others (:meth:`_read`)."""
        proposals = self._peer_proposals.get(t)
        if not proposals:
            return None
        _, place = self._schedule.positions(t, r)
        me = place[self.hub]
        reads = sorted([(g, choices) for (g, round_), choices in proposals.items()
                        if round_ == (r if place[g] < me else r - 1)])
        absent, quiet = self._absent, self._quiet
        index, p_at = cols.index, cols.p_at
        best: list[float] = []
        fail: list[float] = []
        for g, choices in reads:
            if (absent or quiet) and (g in absent or g in quiet):
                continue
            for _, task in choices:
                c = index.get(task)
                if c is None:
                    continue
                if not best:
                    best, fail = [0.0] * len(cols.ids), [1.0] * len(cols.ids)
                p = p_at(c, g - 1)
                if p > best[c]:
                    best[c] = p
                fail[c] *= 1.0 - p
        return (best, fail) if best else None

    def _pending(self, t: int, r: int) -> list[tuple[int, tuple[int, ...]]]:
        """(hub, idle drones) of the observed hubs with idle drones that have not proposed yet, for a
        policy that plans for peers (in round 1: later rounds read proposals)."""
        peer_idle = self._peer_idle.get(t)
        if r != 1 or not peer_idle or not self.policy.plans_for_peers:
            return []
        order, place = self._schedule.positions(t, 1)
        observed, absent = self.observed, self._absent
        return [(h, peer_idle[h]) for h in order[place[self.hub] + 1:]
                if peer_idle.get(h) and h in observed and h not in absent]

    def _current(self, drones: list[int], cols: Columns) -> list[int]:
        """Each drone's choice of this tick's earlier rounds (asked only when some drone has one)."""
        index, choice = cols.index, self._choice
        return [index.get(choice.get(d, -1), IDLE) for d in drones]

    def _lists(self, t: int, drones: list[int], cols: Columns, claims, pending, current) -> ViewLists:
        k, n = len(cols.ids), len(drones)
        best, fail = claims if claims is not None else ([0.0] * k, [1.0] * k)
        waiting: list[int] = []
        weighed: list[float] = []
        for h, idle in pending:  # one row per hub, repeated for its drones
            waiting += idle
            weighed += cols.weighed_list(h - 1) * len(idle)
        return _tuple(ViewLists, (t, drones, cols.ids, cols.deadline_list, cols.p_list(self.hub - 1) * n,
                                  current if current is not None else [IDLE] * n, best, fail, waiting, weighed))

    def _view(self, t: int, drones: list[int], cols: Columns, claims, pending, current) -> HubView:
        k, n = len(cols.ids), len(drones)
        blank = _BLANK.get(k)
        if blank is None:
            blank = _BLANK[k] = (read_only(np.zeros(k)), read_only(np.ones(k)), read_only(np.zeros((0, k))))
        claim_best, claim_fail = (np.array(claims[0]), np.array(claims[1])) if claims is not None else blank[:2]
        pending_drones, weighed = _NO_DRONES, blank[2]
        if pending:
            pending_drones = np.array([d for _, idle in pending for d in idle])
            weighed = cols.weighed([h - 1 for h, idle in pending for _ in idle])
        p_rows = self._rows.get(n)
        if p_rows is None:  # shared by this tick's turns: read-only
            p_rows = self._rows[n] = read_only(np.repeat(cols.p_of(self.hub - 1)[None, :], n, axis=0))
        hubs = self._hub_columns.get(n)
        if hubs is None:
            hubs = self._hub_columns[n] = read_only(np.full(n, self.hub))
        if current is None:
            all_idle = _ALL_IDLE.get(n)
            if all_idle is None:
                all_idle = _ALL_IDLE[n] = read_only(np.full(n, IDLE))
            choices = all_idle
        else:
            choices = np.array(current)
        # positional: half the cost of keywords, in the fields' order
        return HubView(t, np.array(drones), hubs, cols.tasks, cols.starts, cols.deadlines,
                       cols.travel(self.hub - 1, n), p_rows, choices, claim_best, claim_fail, pending_drones, weighed)

    def take_turn(self, t: int, r: int) -> Proposal:
        """This hub's turn in round r: its idle drones respond (or, for a policy that settles, keep its
        last proposal of the tick when the claims it reads are those of that turn); returns the proposal
        to publish, with the wall time the planning took."""
        started = time.perf_counter()
        self.last_round = r
        if not self.can_plan(t):
            return _tuple(Proposal, (t, r, self.hub, (), False, time.perf_counter() - started))
        cols = self._columns(t)
        claims = self._claims(t, r, cols) if self._peer_proposals else None
        pending = self._pending(t, r) if self._peer_idle else []
        if self._settles and claims == self._last_claims and not pending:
            # its answer to these claims, handed back as the current choices, is that answer (Policy: settles)
            return _tuple(Proposal, (t, r, self.hub, self._proposed, False, time.perf_counter() - started))
        drones = self._schedule.drone_order(t, r, self._idle)
        current = self._current(drones, cols) if self._choice else None
        x = None
        weighed = len(drones) + sum([len(idle) for _, idle in pending]) if pending else len(drones)
        if self._respond_lists is not None and weighed * len(cols.ids) < self._list_pairs:
            x = self._respond_lists(self._lists(t, drones, cols, claims, pending, current))
        if x is None:
            x = self.policy.respond(self._view(t, drones, cols, claims, pending, current)).tolist()
        ids = cols.ids
        new = {d: ids[c] for d, c in zip(drones, x) if c != IDLE}
        changed = new != self._choice
        self._choice = new
        proposed = tuple(sorted(new.items()) if len(new) > 1 else new.items())
        if self._settles:
            self._last_claims, self._proposed = claims, proposed
        return _tuple(Proposal, (t, r, self.hub, proposed, changed, time.perf_counter() - started))

    def adopt(self, t: int, choices: Choices) -> Proposal:
        """Take the fleet planner's decisions for this hub's drones (global-view policies)."""
        self.last_round = 1
        self._choice = dict(choices)
        self._last_claims = _NO_TURN
        return Proposal(t=t, round=1, hub=self.hub, choices=tuple(sorted(choices)), changed=False, planning_s=0.0)
