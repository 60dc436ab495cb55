"""The Hungarian baseline: a maximum-weight assignment of idle drones to packages, weight = success
probability p_ik(t) = F(deadline - t) (the current time, eq. (2); the references use the absolute
deadline). Only pairs with p > 0 are dispatched.

The paper defines it centrally. Its decentralised form here: at its turn, a hub solves the assignment
over its own idle drones *and* the idle drones of the hubs it observes that have not proposed yet
this tick (they are still free; their weights are their own p, 0 outside their hub's sensing region),
against the packages it senses that no observed hub has chosen; it applies only its own drones' part.
Exact ties (p saturates at 1) are broken by a fixed perturbation below 1e-9 per pair, which makes the
optimal assignment unique; then the first hub's solution restricted to the others is optimal for
them too, so with every hub seeing every package under the complete graph the hubs' turns reproduce
the centralised assignment exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from agents.policy import IDLE, HubView
from world.streams import counter_uniform_array

TIE_BREAK = 1e-9
_TIE_KEY = 0x5EED_0F_71E5


def tie_break(drones: np.ndarray, tasks: np.ndarray) -> np.ndarray:
    """(n, K) perturbation in [0, TIE_BREAK): a fixed function of (drone, package)."""
    return TIE_BREAK * counter_uniform_array(_TIE_KEY, drones[:, None], tasks[None, :])


@dataclass(frozen=True)
class Hungarian:
    max_rounds: int = 1
    name: str = "hungarian"
    plans_for_peers: bool = True
    global_view: bool = False

    def respond(self, view: HubView) -> np.ndarray:
        n = len(view.current)
        x = np.full(n, IDLE)
        free = np.flatnonzero(~view.claimed)
        if n == 0 or free.size == 0:
            return x
        p = np.vstack([view.p, view.pending])[:, free]
        ids = np.concatenate([view.drones, view.pending_drones])
        weight = np.where(p > 0.0, p + tie_break(ids, view.tasks[free]), 0.0)
        rows, cols = linear_sum_assignment(weight, maximize=True)
        for r, c in zip(rows, cols):
            if r < n and p[r, c] > 0.0:
                x[r] = free[c]
        return x
