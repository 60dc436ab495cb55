"""The world's clock: one tick after another, the same loop for every transport.

Per tick the world sends each hub its report, lets the hubs plan in rounds (a new round only if some
hub's choices differ from its choices of the round before, as the world compares them, up to the
policy's round limit), dispatches every hub's last proposal and commits the tick. A hub's own word
on whether it changed is not read: convergence is what the proposals contain.

How reports reach hubs and proposals come back is the transport's
business: in-process calls (:mod:`comms.local`) or Zenoh messages (:mod:`comms.bus.world_node`).
"""

from __future__ import annotations

import operator
from collections.abc import Callable
from typing import Protocol

from world.comm_schedule import CommSchedule
from world.messages import Commit, Proposal, TickReport
from world.optimum import StepWelfare
from world.results import EpisodeResult
from world.world import World

_idle = operator.attrgetter("idle")
_tuple = tuple.__new__


class Transport(Protocol):
    def send_reports(self, reports: list[TickReport]) -> None: ...

    def proposals(self, t: int, r: int) -> dict[int, Proposal]:
        """Every live hub's round-r proposal of tick t (waiting for them as needed); a hub whose
        proposals are empty in every round of the tick may be left out (missing reads as empty)."""
        ...

    def next_round(self, t: int, r: int) -> None: ...

    def commit(self, commit: Commit) -> None: ...


def settle(round_: Callable[[int], bool], max_rounds: int) -> int:
    """Rounds r = 1, 2, ... of a tick, a new one only while the last changed some proposal (``round_(r)``
    says whether it did), at most ``max_rounds``; the rounds used. The world's loop and the fleet
    planner's rounds both end this way."""
    r = 0
    for r in range(1, max_rounds + 1):
        if not round_(r):
            break
    return r


def run_world(world: World, transport: Transport, horizon: int, max_rounds: int,
              on_tick: Callable[[int], None] | None = None, welfare: StepWelfare | None = None,
              comm: CommSchedule | None = None, at_rest: Callable[[], bool] | None = None) -> EpisodeResult:
    """The episode; with ``welfare``, each step's dispatched welfare and its optimum are recorded too;
    with ``comm``, gamma of the graph in force at each tick. With ``at_rest``, the transport's word,
    once it has the tick's reports, that no hub can plan at it and none would take a later report that
    brings nothing new (:meth:`agents.hub.Hub.at_rest`): the tick takes one round with no proposal
    without asking for it, and the ticks until the world's reports bring something new
    (:meth:`World.quiet_until`) pass without the transport, as they would have gone through it."""
    step_times: list[float] = []
    gammas = comm.gammas(horizon) if comm is not None else []
    rounds_used: list[int] = []
    t = 0
    planning = 0.0
    proposals: dict[int, Proposal] = {}
    quiet_until: float = 0  # the ticks before it pass without the transport
    someone_idle = False  # whether some hub has an idle drone (unchanged over a quiet run)

    def round_(r: int) -> bool:  # round r of tick t
        nonlocal planning, proposals
        if r > 1:
            transport.next_round(t, r)
        before, proposals = proposals, transport.proposals(t, r)
        changed = False
        for h, p in proposals.items():
            planning += p.planning_s
            if not changed and p.choices != (before[h].choices if h in before else ()):
                changed = True
        return changed

    for t in range(horizon):
        planning = 0.0
        proposals = {}
        quiet = t < quiet_until
        if quiet:
            world.pass_tick(t)
            rounds = 1
        else:
            reports = world.begin_tick(t)
            transport.send_reports(reports)
            resting = at_rest is not None and at_rest()
            rounds = 1 if resting else settle(round_, max_rounds)  # resting: every proposal would be empty
            someone_idle = any(map(_idle, reports))
        idle = world.idle_drones(t) if welfare is not None else ()
        if proposals:
            for h, proposal in sorted(proposals.items()):
                if proposal.choices:
                    world.dispatch(t, h, proposal.choices)
        if welfare is not None:
            welfare.record(t, idle, {d: world.flights[d].task for d in idle
                                     if d in world.flights and world.flights[d].depart == t})
        if not quiet:
            transport.commit(_tuple(Commit, (t, rounds, ())))  # the fields in order, as the world's reports
            if resting:
                quiet_until = world.quiet_until(t)
        if world.has_active_packages(t):
            step_times.append(planning)
            if someone_idle:
                rounds_used.append(rounds)
        if on_tick is not None:
            on_tick(t)
    result = world.finish(horizon)
    result.step_times = step_times
    result.rounds = rounds_used
    result.gammas = gammas
    if welfare is not None:
        result.welfare = welfare.steps
    return result
