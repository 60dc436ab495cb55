"""Earliest Due Date first: each idle drone, in turn, takes the available package with the earliest
deadline among those it can reach (p > 0) and that no drone it observes has chosen. (SCoBA.jl's EDD
keeps the *latest* deadline through a loop without a break; this is the rule as named, and ``latest``
the reference's defect, offered as the switch ``edd_latest_deadline``. ``ignores_p``, the switch
``edd_ignores_p``: any package the drone can fly to, hopeless ones included, as the paper's Python code,
which checks only the sensing range.)"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agents import kernels
from agents.policy import IDLE, HubView, ViewLists


@dataclass(frozen=True)
class EDD:
    max_rounds: int = 1
    name: str = "edd"
    plans_for_peers: bool = False
    global_view: bool = False
    latest: bool = False
    ignores_p: bool = False
    centralisable: bool = True  # tested: tests/agents/test_central.py, mrta check-policy

    def respond(self, view: HubView) -> np.ndarray:
        if self.latest or self.ignores_p:
            return self._with_reference_defects(view)
        n, m = view.p.shape
        compiled = kernels.EDD.pick(n * m)
        if compiled is None:
            return np.array(self._scan(ViewLists.of(view)), dtype=int)
        x = np.full(n, IDLE, dtype=np.int64)
        compiled(kernels.flat(view.p), kernels.flat(view.deadlines), ~view.claimed, x)
        return x

    @property
    def list_pairs(self) -> float:
        """A hub's turns as lists at any size (its drones' one row: a short scan,
        :func:`kernels.edd_respond_one_row`); none with the reference's defects, which read arrays."""
        return 0 if self.latest or self.ignores_p else math.inf

    def respond_lists(self, view: ViewLists) -> list[int] | None:
        if self.latest or self.ignores_p:
            return None
        return self._scan(view)

    @staticmethod
    def _scan(view: ViewLists) -> list[int]:
        if len(view.drones) == 1:  # most turns
            return [kernels.edd_respond_alone(view.p, view.deadlines, view.claim_fail)]
        choices = [IDLE] * len(view.drones)
        m = len(view.tasks)
        free = [not f < 1.0 for f in view.claim_fail]
        row = kernels.shared_row(view.p, len(choices), m)
        if row is not None:
            kernels.edd_respond_one_row(row, view.deadlines, free, choices)
        else:
            kernels.edd_respond(view.p, view.deadlines, free, choices)
        return choices

    def _with_reference_defects(self, view: HubView) -> np.ndarray:
        free = ~view.claimed
        x = np.full(len(view.current), IDLE)
        for i in range(len(x)):
            candidates = np.flatnonzero(free & (np.isfinite(view.travel[i]) if self.ignores_p else view.p[i] > 0.0))
            if candidates.size:
                pick = np.argmax if self.latest else np.argmin
                k = int(candidates[pick(view.deadlines[candidates])])
                x[i] = k
                free[k] = False
        return x
