"""An episode's results: what became of each package, and what the world and the clock counted.

Like the messages of a tick (:mod:`world.messages`), these annotations are the one definition of what
travels (``ResultsMsg``); the module imports no numerical code, so that a process that only reads
results (the recorder) loads none.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated

from pydantic import Field

from world.messages import Positive, Seconds
from world.tasks import NonNegative

Step = tuple[NonNegative, Annotated[float, Field(ge=0.0)], Annotated[float, Field(gt=0.0)]]
"""(t, W, W*) of one recorded planning step (:mod:`world.optimum`)."""


@dataclass(frozen=True, slots=True)
class PackageOutcome:
    task: NonNegative
    delivered: bool
    drone: int  # who completed it, -1 if nobody
    time: float | None  # completion time (None if late)


@dataclass
class EpisodeResult:
    """An episode's accounting: the world's (:meth:`World.finish`), then what the clock measured
    (:func:`world.clock.run_world`). Like the messages of a tick, its annotations are the one definition
    of what travels (``ResultsMsg``, bounds included); a field defaulting to nothing may be missing
    from a recording made before it existed."""

    packages: NonNegative
    delivered: NonNegative
    wasted_trips: NonNegative
    too_late_arrivals: NonNegative
    dispatches: NonNegative
    rejected: NonNegative
    outcomes: tuple[PackageOutcome, ...]
    step_times: list[Seconds]  # planning time of each step with an open package
    rounds: list[NonNegative]  # rounds of each of those steps with an idle drone
    wall_time: Seconds = 0.0
    gammas: list[Positive] = field(default_factory=list)  # gamma(G(t)) of the graph in force at each tick
    welfare: list[Step] | None = None  # (t, W, W*) per step, when measured (poa)

    @property
    def late(self) -> int:
        return self.packages - self.delivered

    @property
    def frac_late(self) -> float:
        return self.late / self.packages if self.packages else 0.0
