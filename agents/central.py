"""The centralised versions of the policies: one planner that senses what any hub senses and decides
for every idle drone at once (the paper's Algorithm 1 over all of N^idle; one assignment problem for
Hungarian; one greedy pass for EDD).

It serves as the reference the decentralised hubs must reproduce when every hub sees every package
under the complete graph; the drones respond in the same hub-blocked order the turn protocol draws.
"""

from __future__ import annotations

import time

import numpy as np

from agents.infoset import TaskBook
from agents.policy import IDLE, HubView, Policy
from agents.schedule import TurnSchedule
from agents.ties import TieRule
from world.clock import settle
from world.messages import Proposal, TickReport
from world.scenario import Scenario
from world.travel import Spread


class CentralPlanner:
    def __init__(self, scenario: Scenario, policy: Policy, schedule: TurnSchedule, spread: Spread,
                 hub_of: list[int], ties: TieRule = TieRule(), absolute_deadline: bool = False) -> None:
        self.policy = policy
        self._schedule = schedule
        self._book = TaskBook(scenario, spread, ties, absolute_deadline)
        self._hub_of = hub_of
        self._k = scenario.n_hubs

    def proposals(self, reports: list[TickReport]) -> list[Proposal]:
        """The tick's plan as one proposal per hub; the fleet's whole planning time is booked on the
        first hub, so that a step's time (the sum over hubs) is the planner's."""
        started = time.perf_counter()
        dispatches, _ = self.plan(reports)
        planning = time.perf_counter() - started
        t = reports[0].t
        return [Proposal(t, 1, h, choices, False, planning if i == 0 else 0.0)
                for i, (h, choices) in enumerate(sorted(dispatches.items()))]

    def plan(self, reports: list[TickReport]) -> tuple[dict[int, tuple[tuple[int, int], ...]], int]:
        """Every hub's dispatches for this tick, and the rounds used."""
        t = reports[0].t
        for report in reports:
            self._book.add(report.new_tasks)
        idle = {report.hub: report.idle for report in reports}
        if not any(idle.values()):
            return {h: () for h in idle}, 1
        cols = self._book.columns(t)
        k = len(cols.tasks)
        choice: dict[int, int] = {}

        def round_(r: int) -> bool:
            nonlocal choice
            drones = [d for h in self._schedule.hub_order(t, r) for d in self._schedule.drone_order(t, r, idle[h])]
            hubs = np.array([self._hub_of[d] - 1 for d in drones], dtype=int)
            view = HubView(
                t=t,
                drones=np.array(drones, dtype=int),
                hubs=hubs + 1,
                tasks=cols.tasks,
                starts=cols.starts,
                deadlines=cols.deadlines,
                travel=np.where(cols.in_range[:, hubs], cols.mu[:, hubs], np.inf).T if drones else np.zeros((0, k)),
                p=(cols.p[:, hubs] * cols.in_range[:, hubs]).T if drones else np.zeros((0, k)),
                current=np.array([cols.index.get(choice.get(d, -1), IDLE) for d in drones], dtype=int),
                claim_best=np.zeros(k),
                claim_fail=np.ones(k),
                pending_drones=np.zeros(0, dtype=int),
                pending=np.zeros((0, k)),
            )
            x = self.policy.respond(view)
            new = {d: int(cols.tasks[c]) for d, c in zip(drones, x) if c != IDLE}
            changed = new != choice
            choice = new
            return changed

        rounds = settle(round_, self.policy.max_rounds)
        self._book.mark_attempted(choice.values())
        per_hub: dict[int, list[tuple[int, int]]] = {h: [] for h in idle}
        for d, task in sorted(choice.items()):
            per_hub[self._hub_of[d]].append((d, task))
        return {h: tuple(c) for h, c in per_hub.items()}, rounds
