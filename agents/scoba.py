"""Stochastic Conflict-Based Allocation (SCoBA; Choudhury et al. 2020), the paper's fourth baseline.

SCoBA plans for the whole fleet at once (``global_view``): it runs only as the central planner under
the complete graph, and sees every idle drone and every package any hub senses.

Lower level: a policy tree per idle drone
-----------------------------------------
The drone's candidates are the packages with p > 0 (in its hub's sensing region and reachable), not
excluded by the search and not claimed in the view (never, under the central planner), ordered by
expected completion time max(t + mu, window start) (ties by column); only the first ``max_tasks`` of
them enter the tree. Taking the candidates in that order, each one is inserted under every leaf whose
time tau is before its window end, as a decision:

- *skip*: a leaf with the same time tau;
- *attempt*: success with probability p(tau) = F(deadline - tau) (the Epanechnikov cdf of
  :mod:`world.travel` with the drone's mean travel time and the planner's ``spread``), value
  ``reward``, time = expected return max(tau + mu, start) + mu; failure with probability 1 - p(tau),
  value 0, time = the window end.

Values back up: an attempt is worth sum of probability x (outcome value + best continuation below the
outcome), a decision node the max over its children. The drone's allocation is found by walking down
the root's skip chain while skip is worth strictly more than attempt (ties go to attempt); its value
is the tree's (the root's) value. A drone whose tree has no decision under the root stays idle.

Representation. A subtree depends only on its root's time and depth (the index of the next
candidate), so the tree is stored as its distinct states per depth: depth j holds the sorted array of
the outcome times that reach it (identical subtrees are shared; the tree is their unfolding, with the
same backed-up values). Each depth carries, per state, p, 1 - p and the indices of its skip, success
and failure children in the next depth. A state at or after the latest window end of the candidates
still to come can attempt nothing more and is merged into one dead state (time inf, value 0), and a
candidate is not inserted under a state where p(tau) = 0, whose attempt can never beat skip (the
value function falls with time, so the failure continuation is worth at most skip's): neither changes
a backed-up value. The states are built once per respond call over *all* candidates; a tree with
excluded tasks always skips them, so its states are a subset of those, and only its values are
re-backed-up: the values at depth j depend only on which candidates from depth j on are excluded, and
are cached under that key, so a re-plan only recomputes the depths above its deepest new exclusion.

The tree grows exponentially with its depth: uncapped, a 10-depot hub sensing over 100 packages at
t = 0 would need more than 10^8 states and gigabytes. ``max_states`` bounds the distinct states of
a tree (all depths, before exclusions): a candidate whose depth would pass it is left out like one
past ``max_tasks``. At the default configuration trees stay below a few thousand states, so it
binds only where the uncapped tree could not be built at all.

Upper level: conflict-based search
----------------------------------
A node holds each hub's exclusions and each idle drone's allocation (package, value); nodes sit in a
max-heap by total value (ties: first created first). Pop the best. A conflict is a package allocated
to two or more drones; the first (lowest column) is resolved by one child per claimant, where that
claimant keeps it and the other claimants' hubs exclude it (exclusions accumulate down the search)
and re-plan. A node without conflicts is returned. After ``conflict_threshold`` expansions the next
node popped is returned as the best so far; if it still holds conflicts, each conflicting package
stays with its highest-value claimant (ties: first row) and the other claimants idle. A child whose
exclusions equal an earlier node's is not pushed again (same node, same subtree). As in SCoBA.jl,
only the allocated (first) packages conflict: a package deeper in several drones' trees counts in
each of their values.

Drones of one hub take turns, as in SCoBA.jl: within a hub, each idle drone plans with the hub's
exclusions plus the packages its hub-mates before it (in the view's row order, the turn order) took,
so conflicts arise only between hubs and the search's agents are the hubs. Reproduced because a hub's
idle drones have identical rows in the view (same p and travel): without turns they would build
identical trees, all claim the same package, and the search would spend its expansions on symmetric
conflicts. A hub's drones are the rows with its number in ``view.hubs``.

Differences from SCoBA.jl (see shared/docs/reference-notes.md): its listed defects fixed, one
simplification of the search and one bound added:

- success outcomes back up ``reward``, not 1.0;
- p is evaluated at the node's time, F(deadline - tau), not at the absolute deadline;
- a fresh tree every call (no state between calls), and no orphaned subtrees: every depth's states
  hang under the previous depth's, whatever the window starts;
- a child of the search resolves one conflict (the first) and excludes only that package from the
  other claimants, rather than one child per conflicting package and claimant excluding all
  currently allocated tasks;
- deterministic, with no dependence on a hash seed: ties by column, by row and by creation order;
- ``max_states`` (above) has no counterpart in SCoBA.jl.

Two of the reference's defects are offered as switches (:mod:`world.reference`): ``absolute_deadline``
evaluates every p at the absolute deadline, F(deadline), whatever the node's time (the view's p, which
decides the candidates, is then F(deadline) too); ``unit_backup`` backs a success outcome up as
max(reward, 1 + its continuation), as the paper's Python port does (its success leaves start at the
reward and the back-up adds 1.0 to the best decision below), instead of reward + continuation. Not
offered: a tree kept between calls (SCoBA.jl; the port clears it every call, and the project's
policies hold no state between calls), the orphaned subtrees (the port inserts candidates sorted by
window start, where the first alone can replace the root's children) and the hash-seed dependence.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from agents.policy import IDLE, HubView
from world.travel import Spread, inverse_half_width, prepared_cdf

_INF = float("inf")


class ScobaParams(BaseModel):
    """SCoBA's parameters (a ``[scoba]`` table in the configuration file)."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)

    max_tasks: int = Field(100_000, ge=1, description="candidates per drone's policy tree (the reference's "
                           "scaling runs use 20; the tree grows exponentially with it)")
    conflict_threshold: int = Field(100, ge=1, description="search nodes expanded before returning the best so far")
    reward: float = Field(1000.0, gt=0.0, allow_inf_nan=False, description="value of a completed package")
    max_states: int = Field(200_000, ge=1, description="distinct states per policy tree; a candidate whose "
                            "depth would pass it is left out like one past max_tasks (not in SCoBA.jl)")


class PolicyTree:
    """One drone's policy tree over its candidates at time t, for any set of excluded candidates."""

    def __init__(self, t: float, columns: np.ndarray, mu: np.ndarray, start: np.ndarray, deadline: np.ndarray,
                 spread: Spread, reward: float, max_tasks: int, max_states: int, absolute_deadline: bool = False,
                 unit_backup: bool = False) -> None:
        self.columns = columns.tolist()  # in order of expected completion: depth j inserts columns[j]
        self.position = {c: j for j, c in enumerate(self.columns)}
        self._mu = mu.tolist()
        self._inv = inverse_half_width(mu, spread).tolist()
        self._start = start.tolist()
        self._deadline = deadline.tolist()
        self._reward = reward
        self._max_tasks = max_tasks
        self._max_states = max_states
        self._absolute = absolute_deadline
        self._unit_backup = unit_backup
        m = len(self.columns)
        self._limit = m  # depths the state budget allows (known once reached)
        self._n_states = 1
        # from depth j on, the latest window end: a state at or after it is dead
        self._last_end = (np.maximum.accumulate(deadline[::-1])[::-1].tolist() if m else []) + [-_INF]
        self._states = [np.array([t if t < self._last_end[0] else _INF])]
        self._root = [0]  # index of the root's skip chain in each depth
        self._p: list[np.ndarray] = []
        self._q: list[np.ndarray] = []
        self._success: list[np.ndarray] = []
        self._failure: list[np.ndarray] = []
        self._skip: list[np.ndarray] = []
        self._root_decides: list[bool] = []
        self._values: dict[tuple[int, int], tuple[np.ndarray, int]] = {}

    def _grow(self, depth: int) -> None:
        """Build the states down to ``depth``, or to where the state budget stops them."""
        for j in range(len(self._p), min(depth, self._limit)):
            tau = self._states[j]
            n = len(tau)
            mu, start, end = self._mu[j], self._start[j], self._deadline[j]
            p = prepared_cdf(np.full(n, end) if self._absolute else end - tau, mu, self._inv[j])
            decides = (tau < end) & (p > 0.0)
            # children's times: skip, success, failure; a state that does not decide gets its skip
            # child as success and failure too, with p = 0, so that attempt equals skip there
            children = np.empty(2 * n + 1)
            children[:n] = tau
            children[n:2 * n] = np.where(decides, np.maximum(tau + mu, start) + mu, tau)
            children[2 * n] = end
            children[children >= self._last_end[j + 1]] = _INF
            ordered = np.sort(children)
            distinct = np.empty(2 * n + 1, dtype=bool)
            distinct[0] = True
            np.not_equal(ordered[1:], ordered[:-1], out=distinct[1:])
            nxt = ordered[distinct]
            if self._n_states + len(nxt) > self._max_states:
                self._limit = j
                return
            self._n_states += len(nxt)
            index = np.searchsorted(nxt, children)
            i_skip = index[:n]
            self._states.append(nxt)
            self._skip.append(i_skip)
            self._success.append(index[n:2 * n])
            self._failure.append(np.where(decides, index[2 * n], i_skip))
            p *= decides
            self._p.append(p)
            self._q.append(1.0 - p)
            r = self._root[j]
            self._root_decides.append(bool(decides[r]))
            self._root.append(int(i_skip[r]))

    def _depth(self, mask: int) -> int:
        """One past the last of the first ``max_tasks`` candidates not excluded (within the budget)."""
        last, kept = -1, 0
        for j in range(self._limit):
            if not mask >> j & 1:
                last, kept = j, kept + 1
                if kept == self._max_tasks:
                    break
        return last + 1

    def plan(self, excluded: frozenset[int] | set[int]) -> tuple[int, float]:
        """(column allocated, or IDLE; the tree's value) with the ``excluded`` columns left out."""
        m = len(self.columns)
        mask = 0
        for c in excluded:
            j = self.position.get(c)
            if j is not None:
                mask |= 1 << j
        depth = self._depth(mask)
        self._grow(depth)
        if len(self._p) < depth:
            depth = self._depth(mask)
        if depth == 0:
            return IDLE, 0.0
        mask |= ((1 << m) - 1) ^ ((1 << depth) - 1)  # beyond the cap: skipped like an exclusion
        values = self._values
        top = depth
        for j in range(depth):
            if (j, mask >> j) in values:
                top = j
                break
        if top == depth:
            v, choice = np.zeros(len(self._states[depth])), -1
        else:
            v, choice = values[(top, mask >> top)]
        reward = self._reward
        for j in range(top - 1, -1, -1):
            skip = v[self._skip[j]]
            if mask >> j & 1:
                v = skip
            else:
                after = v[self._success[j]]
                success = np.maximum(reward, 1.0 + after) if self._unit_backup else reward + after
                attempt = self._p[j] * success + self._q[j] * v[self._failure[j]]
                r = self._root[j]
                if self._root_decides[j] and attempt[r] >= skip[r]:
                    choice = j
                v = np.maximum(attempt, skip)
            values[(j, mask >> j)] = (v, choice)
        return (IDLE if choice < 0 else self.columns[choice]), float(v[0])


HubPlan = tuple[tuple[tuple[int, float], ...], float]  # each drone's (column, value) in turn; their total


class Allocation(NamedTuple):
    """What the search returns, per row of the view."""

    choices: np.ndarray  # (n,) column or IDLE
    values: np.ndarray  # (n,) each drone's tree value under its node's exclusions (0 if idle)
    expansions: int  # search nodes expanded
    conflict_free: bool  # False: returned at the threshold, conflicts resolved by value


class _Search:
    """The conflict-based search of one respond call (hubs are its agents; their drones take turns)."""

    def __init__(self, trees: list[PolicyTree], hub_sizes: list[int], threshold: int) -> None:
        self._trees = trees
        self._hub_sizes = hub_sizes
        self._threshold = threshold
        self._hub_plans: dict[tuple[int, frozenset[int]], HubPlan] = {}

    def hub_plan(self, h: int, excluded: frozenset[int]) -> HubPlan:
        key = (h, excluded)
        cached = self._hub_plans.get(key)
        if cached is not None:
            return cached
        tree = self._trees[h]
        taken = set(excluded)
        plan = []
        col = 0
        for _ in range(self._hub_sizes[h]):
            # once a drone finds nothing, its later hub-mates (same exclusions) find nothing either
            col, value = tree.plan(taken) if col != IDLE else (IDLE, 0.0)
            plan.append((col, value))
            taken.add(col)
        result = (tuple(plan), sum(v for _, v in plan))
        self._hub_plans[key] = result
        return result

    @staticmethod
    def first_conflict(plans: tuple[HubPlan, ...]) -> tuple[int, list[int]] | None:
        """The lowest column allocated in two or more hubs, and those hubs."""
        claimants: dict[int, list[int]] = {}
        for h, (plan, _) in enumerate(plans):
            for col, _ in plan:
                if col != IDLE:
                    claimants.setdefault(col, []).append(h)
        conflicts = [c for c, hubs in claimants.items() if len(hubs) > 1]
        if not conflicts:
            return None
        k = min(conflicts)
        return k, claimants[k]

    def run(self) -> tuple[list[tuple[tuple[int, float], ...]], int, bool]:
        """Each hub's drones' (column, value), the expansions, and whether it is conflict-free."""
        hubs = range(len(self._trees))
        exclusions: tuple[frozenset[int], ...] = tuple(frozenset() for _ in hubs)
        plans = tuple(self.hub_plan(h, exclusions[h]) for h in hubs)
        counter = 0
        heap = [(-sum(total for _, total in plans), counter, exclusions, plans)]
        seen = {exclusions}
        expansions = 0
        while True:
            _, _, exclusions, plans = heapq.heappop(heap)
            conflict = self.first_conflict(plans)
            if conflict is None:
                return [plan for plan, _ in plans], expansions, True
            if expansions == self._threshold:
                return self._by_value(plans), expansions, False
            expansions += 1
            k, claimants = conflict
            for keeper in claimants:
                child_excl = list(exclusions)
                child_plans = list(plans)
                for h in claimants:
                    if h != keeper:
                        child_excl[h] = exclusions[h] | {k}
                        child_plans[h] = self.hub_plan(h, child_excl[h])
                key = tuple(child_excl)
                if key in seen:
                    continue
                seen.add(key)
                counter += 1
                heapq.heappush(heap, (-sum(total for _, total in child_plans), counter, key, tuple(child_plans)))

    @staticmethod
    def _by_value(plans: tuple[HubPlan, ...]) -> list[tuple[tuple[int, float], ...]]:
        """Each conflicting package kept by its highest-value claimant (first on ties); the others idle."""
        best: dict[int, tuple[float, int, int]] = {}
        for h, (plan, _) in enumerate(plans):
            for i, (col, value) in enumerate(plan):
                if col != IDLE and (col not in best or value > best[col][0]):
                    best[col] = (value, h, i)
        return [tuple((col, value) if col == IDLE or best[col][1:] == (h, i) else (IDLE, 0.0)
                      for i, (col, value) in enumerate(plan))
                for h, (plan, _) in enumerate(plans)]


@dataclass(frozen=True)
class SCoBA:
    params: ScobaParams = field(default_factory=ScobaParams)
    spread: Spread = Spread.STD
    name: str = "scoba"
    max_rounds: int = 1
    plans_for_peers: bool = False
    global_view: bool = True
    absolute_deadline: bool = False  # reference switches (see the module's docstring)
    unit_backup: bool = False

    def respond(self, view: HubView) -> np.ndarray:
        return self.allocate(view).choices

    def allocate(self, view: HubView) -> Allocation:
        n = len(view.drones)
        choices, values = np.full(n, IDLE), np.zeros(n)
        available = ~view.claimed
        planning = ((view.p > 0.0) & available).any(axis=1)
        rows_of: dict[int, list[int]] = {}
        for i in np.flatnonzero(planning).tolist():
            rows_of.setdefault(int(view.hubs[i]), []).append(i)
        if not rows_of:
            return Allocation(choices, values, 0, True)
        hub_rows = list(rows_of.values())
        trees = [self._tree(view, rows[0], available) for rows in hub_rows]
        search = _Search(trees, [len(rows) for rows in hub_rows], self.params.conflict_threshold)
        plans, expansions, conflict_free = search.run()
        for rows, plan in zip(hub_rows, plans):
            for i, (col, value) in zip(rows, plan):
                choices[i], values[i] = col, value
        return Allocation(choices, values, expansions, conflict_free)

    def _tree(self, view: HubView, i: int, available: np.ndarray) -> PolicyTree:
        cols = np.flatnonzero((view.p[i] > 0.0) & available)
        mu = view.travel[i, cols]
        completion = np.maximum(view.t + mu, view.starts[cols])
        order = np.argsort(completion, kind="stable")
        cols, mu = cols[order], mu[order]
        return PolicyTree(float(view.t), cols, mu, view.starts[cols], view.deadlines[cols], self.spread,
                          self.params.reward, self.params.max_tasks, self.params.max_states, self.absolute_deadline,
                          self.unit_backup)
