"""Packages (tasks): their tuple (reveal time, window, location) and the online arrival stream."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Annotated

from pydantic import Field

if TYPE_CHECKING:  # the package tuple travels on the wire: a recorder reads it without numpy or the map
    import numpy as np

    from world.scenario import Box, CityMap

NonNegative = Annotated[int, Field(ge=0)]  # packages, drones and ticks are numbered from 0


@dataclass(frozen=True, slots=True)
class Task:
    """A package: revealed at ``reveal``, to be delivered at (lat, lon) within [start, deadline].
    ``cell`` is the location's nearest Halton point (where the travel-time matrix is read)."""

    id: NonNegative
    reveal: NonNegative
    start: float
    deadline: float
    lat: float
    lon: float
    cell: NonNegative


def generate_tasks(
    rng: np.random.Generator, box: Box, *, initial: int, p_new: float, window: float, arrivals_until: int,
    city: CityMap | None = None,
) -> list[Task]:
    """``initial`` packages at t = 0, then at each step t < ``arrivals_until`` one more with
    probability ``p_new``. A package revealed at t opens at t + U(w/2, w) and stays open U(w/2, w).
    ``city``: the map whose Halton points the locations snap to (default: the paper's)."""
    import numpy as np

    from world.scenario import city_map

    arrives = rng.random(arrivals_until) < p_new
    reveal = np.concatenate([np.zeros(initial, dtype=int), np.flatnonzero(arrives)])
    n = len(reveal)
    start = reveal + rng.uniform(window / 2, window, n)
    duration = rng.uniform(window / 2, window, n)
    lat = rng.uniform(*box.lat, n)
    lon = rng.uniform(*box.lon, n)
    cell = (city or city_map()).snap(lat, lon) if n else np.zeros(0, int)
    # as Python numbers in one call per column: the same values as element by element, a fraction of the cost
    return list(map(Task, range(n), reveal.tolist(), start.tolist(), (start + duration).tolist(), lat.tolist(),
                    lon.tolist(), cell.tolist()))
