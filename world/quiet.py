"""Which hubs cannot plan at a tick, as the world knows it from the reports it sends: a transport
that delivers every message (hub processes on Zenoh, a recording's audit) need not wait for them,
and need not send a report that would tell one of them nothing (:meth:`Quiet.withheld`)."""

from __future__ import annotations

from world.comm_schedule import CommSchedule
from world.messages import TickReport


def speaks(hub: int, quiet, absent) -> bool:
    """Whether a hub takes turns at a tick: unless the world names it among those that cannot plan
    (``quiet``), or counts it out (``absent``: then it speaks, to be heard alive and let back in)."""
    return hub not in quiet or hub in absent


class Quiet:
    """Which hubs cannot plan at a tick, as far as the world knows from the reports it sends them: no
    idle drone, or none of the packages it was sent still open and not reported attempted to it (a
    hub's information set holds at most those). Such a hub's proposals would be empty in every round:
    it takes no turn in the tick (:func:`speaks`), the world does not wait for it, and the
    reports of its observers name it, so that no turn waits for it either (an observer would have
    learnt as much from its empty proposals).

    ``withhold``: whether reports may be withheld (:meth:`withheld`), for a policy whose hubs read no
    peer's status and that has no fleet planner reading every report."""

    def __init__(self, graph: CommSchedule, hubs: list[int], *, withhold: bool = False) -> None:
        self._graph = graph
        self._open: dict[int, dict[int, float]] = {h: {} for h in hubs}  # hub -> package -> deadline
        self._withhold = withhold
        self._resting: dict[int, tuple[int, ...]] = {}  # hub quiet at its last report -> that report's idle drones

    def withheld(self, reports: list[TickReport], absent) -> set[int]:
        """The hubs whose report of this tick need not be sent (asked before :meth:`tick`): each was
        quiet at its last report (so could not plan), and this one brings it no package, no arrival,
        the same idle drones and attempts on none of the packages it may hold, while no hub is out
        of the tick. Such a hub still cannot plan, and what it holds is what it would hold had it
        taken the report (``mrta audit`` checks that a report missing from a recording is one of
        these). A hub to be sent a resync is :meth:`forget`-ten first."""
        if not self._withhold or absent or not self._resting:
            return set()
        out = set()
        for r in reports:
            idle = self._resting.get(r.hub)
            if (idle is not None and r.idle == idle and not r.new_tasks and not r.arrivals
                    and not any(k in self._open[r.hub] for k in r.attempted)):
                out.add(r.hub)
        return out

    def forget(self, hub: int) -> None:
        """The hub lost what it was sent (it is sent a resync): its next report is not withheld."""
        self._resting.pop(hub, None)

    def tick(self, reports: list[TickReport]) -> tuple[set[int], dict[int, tuple[int, ...]]]:
        """The reports' tick's quiet hubs, and for each hub those among itself and the hubs it observes."""
        t = reports[0].t
        quiet = set()
        for r in reports:
            book = self._open[r.hub]
            for task in r.new_tasks:
                book[task.id] = task.deadline
            for k in r.attempted:
                book.pop(k, None)
            for k in [k for k, deadline in book.items() if deadline < t]:
                del book[k]
            if not r.idle or not book:
                quiet.add(r.hub)
                self._resting[r.hub] = r.idle
            else:
                self._resting.pop(r.hub, None)
        if not quiet:
            return quiet, {}
        period = self._graph.period(t)
        return quiet, {r.hub: tuple(sorted(quiet & (self._graph.observed(r.hub, period) | {r.hub}))) for r in reports}
