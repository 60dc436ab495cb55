"""The tie rule: which of several equally valued packages a policy prefers.

The success probability p_ik(t) = F(deadline - t) is exactly 1 whenever the slack exceeds the
Epanechnikov support (about 1.75 mu), so at most dispatches many packages are worth the same to a
drone, and the choice among them decides the outcome. The paper states no rule; it is an
experimental factor (``ties`` in the configuration), one rule shared by every policy:

- ``index``: the lowest package number (the reference code's implicit order for IBR, EDD, Hungarian);
- ``deadline``: the earliest deadline, then the lowest package number;
- ``random``: a seeded random order, a pure function of the episode's tie stream, the tick and the
  package (common random numbers: two policies on one seed face the same order).

A hub's view lists its available packages in the rule's order of preference, and every policy takes
the first of equally valued candidates in that order (IBR's strict-improvement scan, EDD's earliest
deadline, SCoBA's candidate and conflict order; Hungarian adds the order as an exact secondary
objective, :mod:`agents.hungarian`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from world.config import Ties
from world.streams import counter_uniform_array


@dataclass(frozen=True)
class TieRule:
    rule: Ties = "index"
    key: int = 0  # the episode's tie stream (used by ``random`` only)

    def order(self, t: int, tasks: list[int], deadlines: Sequence[float] | np.ndarray) -> list[int] | None:
        """The permutation that lists packages (given sorted by number) in order of preference, or
        None when that is their order already (``index``)."""
        if self.rule == "index" or len(tasks) < 2:
            return None
        if self.rule == "deadline":
            return np.lexsort((np.array(tasks), np.array(deadlines, dtype=float))).tolist()
        return np.argsort(counter_uniform_array(self.key, np.int64(t), np.array(tasks)), kind="stable").tolist()
