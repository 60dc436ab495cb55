"""Iterative Best Response (the paper's Algorithm 1), one hub's turn.

Each idle drone in turn picks the package of largest marginal contribution to its locally observed
welfare, U_i(k) = W_i(k, x_-i) - W_i(idle, x_-i), given the current choices x_-i of every drone it
observes (its own hub's and the observed hubs'). As in Algorithm 1, k* starts idle with u* = 0 and
only a strictly larger U replaces it, scanning packages in increasing number; a drone whose best
response differs from its current choice switches and marks the round as changed.

Local welfare (``welfare``):
- ``"max"`` (the paper's equation): W = sum_k max_{j: x_j = k} p_jk, so U_i(k) = max(0, p_ik - best_k);
- ``"at-least-one"`` (the paper's public code): W = sum_k 1 - prod_{j: x_j = k} (1 - p_jk), so
  U_i(k) = p_ik * prod_{j != i: x_j = k} (1 - p_jk).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agents import kernels
from agents.policy import IDLE, LIST_PAIRS, HubView, ViewLists


def marginal_gains(view: HubView, x, i: int, welfare: str) -> np.ndarray:
    """U_i(k) for every available package k, given the other drones' choices ``x``."""
    p = view.p
    if welfare == "max":
        best = view.claim_best.copy()
        for j, k in enumerate(x):
            if k != IDLE and j != i and p[j, k] > best[k]:
                best[k] = p[j, k]
        return np.maximum(p[i] - best, 0.0)
    fail = view.claim_fail.copy()
    for j, k in enumerate(x):
        if k != IDLE and j != i:
            fail[k] *= 1.0 - p[j, k]
    return p[i] * fail


@dataclass(frozen=True)
class IBR:
    welfare: str = "max"
    max_rounds: int = 500
    name: str = "ibr"
    plans_for_peers: bool = False
    global_view: bool = False
    centralisable: bool = True  # tested: tests/agents/test_central.py, mrta check-policy

    def respond(self, view: HubView) -> np.ndarray:
        """Each drone in turn takes the first package of largest positive U_i(k) (:func:`marginal_gains`),
        else stays idle."""
        n, m = view.p.shape
        compiled = kernels.IBR.pick(n * m)
        if compiled is None:
            return np.array(self._scan(ViewLists.of(view)), dtype=int)
        x = view.current.astype(np.int64)
        compiled(kernels.flat(view.p), kernels.flat(view.claim_best), kernels.flat(view.claim_fail), x,
                 self.welfare == "max", np.empty(m))
        return x

    @property
    def settles(self) -> bool:
        """Under welfare max, yes (``settles`` in :mod:`agents.policy`): a hub's drones share one row, so a
        package another of them chooses is worth nothing more to a drone, and each drone in turn takes
        the first package of the ranking by worth that no other chooses (:func:`kernels.ibr_respond_one_row`).
        Then every package ranked before the last one taken is held, so one turn leaves the drones on
        the top of the ranking, one each, and a turn from there finds each drone's own package the first
        free to it, in any drone order (tested exhaustively on small hubs). Not claimed under
        at-least-one, where a drone may join another's package: no search found a second turn that
        moves one, but nothing above proves it."""
        return self.welfare == "max"

    @property
    def list_pairs(self) -> float:
        """A hub's turns as lists at any size under welfare max (its drones' one row: a short scan,
        :func:`kernels.ibr_respond_one_row`), else below the compiled kernel's size."""
        return math.inf if self.welfare == "max" else LIST_PAIRS

    def respond_lists(self, view: ViewLists) -> list[int] | None:
        if self.welfare != "max" and kernels.IBR.pick(len(view.p)) is not None:
            return None
        return self._scan(view)

    def _scan(self, view: ViewLists) -> list[int]:
        if len(view.drones) == 1:  # most turns
            return [kernels.ibr_respond_alone(view.p, view.claim_best, view.claim_fail, self.welfare == "max")]
        x = list(view.current)
        m = len(view.tasks)
        row = kernels.shared_row(view.p, len(x), m) if self.welfare == "max" else None
        if row is not None:
            kernels.ibr_respond_one_row(row, view.claim_best, x)
        else:
            kernels.ibr_respond(view.p, view.claim_best, view.claim_fail, x, self.welfare == "max", [0.0] * m)
        return x
