"""Which hubs cannot plan at a tick, as the world knows it from the reports it sends: a transport
that delivers every message (hub processes on Zenoh, a recording's audit) need not wait for them."""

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
    learnt as much from its empty proposals)."""

    def __init__(self, graph: CommSchedule, hubs: list[int]) -> None:
        self._graph = graph
        self._open: dict[int, dict[int, float]] = {h: {} for h in hubs}  # hub -> package -> deadline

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
        if not quiet:
            return quiet, {}
        period = self._graph.period(t)
        return quiet, {r.hub: tuple(sorted(quiet & (self._graph.observed(r.hub, period) | {r.hub}))) for r in reports}
