"""Each planning step against its one-shot optimum: the empirical price of anarchy.

The paper's welfare of a step t is W(x) = sum_k max_{i: x_i = k} p_ik(t) over the step's idle drones.
A second drone on a package adds nothing to it, so its maximum over all profiles is a maximum-weight
assignment of idle drones to packages, weight p_ik(t) = F_{eta(i)k}(deadline_k - t) (eq. (2)), where
drone i may take package k only if its hub senses k. Per step the world records

- W: the welfare of what the hubs dispatched this step (dispatches the world accepted);
- W*: that assignment's optimum (``scipy.optimize.linear_sum_assignment``).

Which packages W* may use: those the *world* knows to be revealed, still open (deadline >= t) and
never dispatched to before t (by any hub). That is the available set K'_it of eq. (6) under full
information, the set the paper's one-shot game is played over: a package already attempted is held
by a drone in flight, so a fresh drone on it adds nothing to the fleet (the welfare's "a second drone
adds nothing", across time), and counting it would let W* double up on packages no policy under the
complete graph could choose. The world's other reading, "not completed yet", would count such
packages again and is not used. The same set weighs W: a dispatch to a package outside it (one an
unobserved hub already attempted, which a hub under a sparse graph cannot know) adds 0. Then W <= W*
at every step: taking the best drone of each package dispatched gives an assignment of value W.

The weights use the policies' reading of the spread (``planner_spread``): W/W* measures the game the
hubs play, not the world's physics. Steps with W* = 0 (nothing any idle drone could gain) are not
recorded.

The guarantee beside the measurement (:func:`poa_bound`): IBR's drones maximise their marginal
contribution to a monotone submodular welfare, a valid utility game, so every Nash equilibrium has at
least half the optimal welfare (Vetta, FOCS 2002) when every drone observes every other. Grimsman,
Brown and Marden, "Valid Utility Games with Information Sharing Constraints" (arXiv:2209.07055,
IEEE 2022), bound how this degrades when agents only observe the decisions of their neighbours in an
information graph G; the form used here, PoA >= 1 / (1 + gamma(G)) with gamma(G) the number of
information groups (1 for the complete graph: the 1/2 above), is the one the project's reference
notes quote. The paper's own abstract states the 1/2 and that it degrades with the graph; its
theorem's exact statement could not be checked against the paper's text here. Two caveats: the bound
is for equilibria (IBR stops after ``max_rounds`` even if not converged), and under a sparse graph a
hub's available set also keeps packages an unobserved hub attempted at *earlier* steps, which the
bound's one-shot model does not capture (such dispatches count 0 in W).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from world.results import Step
from world.tasks import Task
from world.travel import Spread, inverse_half_width, prepared_cdf


def poa_bound(gamma: int) -> float:
    """The valid-utility-game guarantee on W/W* at an equilibrium, under an information graph with
    gamma information groups: 1 / (1 + gamma) (Grimsman, Brown and Marden, arXiv:2209.07055, as quoted
    above); gamma = 1 (full information) gives Vetta's 1/2."""
    if gamma < 1:
        raise ValueError(f"gamma must be at least 1, not {gamma}")
    return 1.0 / (1.0 + gamma)


def assignment_optimum(weights: np.ndarray) -> float:
    """max over assignments (each row at most one column, each column at most one row) of the sum of
    the chosen weights (weights >= 0, so leaving a row out is never better)."""
    if weights.size == 0:
        return 0.0
    from scipy.optimize import linear_sum_assignment  # only runs that record the optimum need SciPy

    rows, cols = linear_sum_assignment(weights, maximize=True)
    return float(weights[rows, cols].sum())


def profile_welfare(weights: np.ndarray, choice: Sequence[int]) -> float:
    """sum_k max_{i: choice_i = k} weights[i, k]; choice_i < 0 is idle."""
    best: dict[int, float] = {}
    for i, k in enumerate(choice):
        if k >= 0 and weights[i, k] > best.get(k, 0.0):
            best[k] = float(weights[i, k])
    return sum(best.values())


class StepWelfare:
    """Records (t, W, W*) for every step of one episode; the world's clock feeds it."""

    def __init__(self, tasks: Sequence[Task], hub_of: Sequence[int], mu: np.ndarray, visible: np.ndarray,
                 spread: Spread) -> None:
        self._reveal = np.array([k.reveal for k in tasks], dtype=int)
        self._deadline = np.array([k.deadline for k in tasks], dtype=float)
        self._mu = np.asarray(mu, dtype=float).reshape(len(tasks), -1)
        self._inv = inverse_half_width(self._mu, spread)
        self._visible = np.asarray(visible, dtype=bool).reshape(len(tasks), -1)
        self._hub_of = np.asarray(hub_of, dtype=int)
        self._attempted = np.zeros(len(tasks), dtype=bool)
        self.steps: list[Step] = []

    @classmethod
    def of(cls, world, spread: Spread) -> StepWelfare:
        """For a :class:`world.world.World` (its packages, hubs and sensing regions)."""
        tasks = world.tasks
        if tasks:
            mu, _ = world.scenario.mean_travel([k.lat for k in tasks], [k.lon for k in tasks], [k.cell for k in tasks])
        else:
            mu = np.zeros((0, world.n_hubs))
        return cls(tasks, world.hub_of, mu, world.visible, spread)

    def available(self, t: int) -> np.ndarray:
        """Packages revealed by t, open at t and never dispatched to before t (the yardstick's set)."""
        return np.flatnonzero((self._reveal <= t) & (self._deadline >= t) & ~self._attempted)

    def weights(self, t: int, drones: Sequence[int], tasks: np.ndarray) -> np.ndarray:
        """(drones, tasks) p_ik(t) of each drone's hub, 0 where its hub does not sense the package."""
        hubs = self._hub_of[np.asarray(drones, dtype=int)] - 1
        mu, inv = self._mu[tasks][:, hubs], self._inv[tasks][:, hubs]
        p = prepared_cdf(self._deadline[tasks][:, None] - t, mu, inv)
        return (p * self._visible[tasks][:, hubs]).T

    def record(self, t: int, idle: Sequence[int], dispatched: dict[int, int]) -> Step | None:
        """Step t: ``idle`` the drones idle before the dispatch, ``dispatched`` drone -> package of the
        dispatches the world accepted. Returns the recorded step, if any."""
        step = None
        tasks = self.available(t)
        if len(idle) and tasks.size:
            w = self.weights(t, idle, tasks)
            optimum = assignment_optimum(w)
            if optimum > 0.0:
                column = {int(k): c for c, k in enumerate(tasks)}
                choice = [column.get(dispatched.get(d, -1), -1) for d in idle]
                step = (t, profile_welfare(w, choice), optimum)
                self.steps.append(step)
        if dispatched:
            self._attempted[list(dispatched.values())] = True
        return step


def ratios(steps: Iterable[Step]) -> np.ndarray:
    return np.array([w / opt for _, w, opt in steps if opt > 0.0], dtype=float)


def poa_summary(step_lists: Iterable[Iterable[Step]]) -> dict[str, float | int | None]:
    """W/W* over every recorded step of every episode: mean, 5th percentile, minimum, and the steps."""
    r = np.concatenate([ratios(s) for s in step_lists] or [np.zeros(0)])
    if not r.size:
        return {"poa_mean": None, "poa_p5": None, "poa_min": None, "poa_steps": 0}
    return {"poa_mean": float(r.mean()), "poa_p5": float(np.percentile(r, 5)), "poa_min": float(r.min()),
            "poa_steps": int(r.size)}
