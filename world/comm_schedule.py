"""A communication graph that changes during an episode: the schedule, its periods, gamma per period.

A schedule is a list of entries ``{at = TICK, graph = SPEC, add = [[h1, h2], ...], remove = [...],
every = N}``: at tick ``at`` the graph in force becomes ``graph`` (a name or an edge-list file, as
``--graph``; with ``undirected``, made undirected like the configuration's), then the ``remove``d
edges go and the ``add``ed ones come (directed, as written); with ``every`` the entry repeats every N
ticks to the end of the episode. The configuration's graph holds from tick 0 to the first change.
Each stretch of ticks under one graph is a *period* (numbered from 0); a change that gives the same
edges still starts a period, since the Zenoh deployment encodes the period in its keys.

What a hub may learn at tick t follows the graph in force at t: it reads the proposals (and statuses)
of the hubs it observes then, and marks their committed packages as attempted. What it learned under
an earlier graph it keeps: a package once known to be attempted stays so.

Validated up front, one line per error: entries' ticks increasing and within 1..horizon-1, no two
entries on one tick (repeats included), hubs in 1..H, no self-loop, no removal of an absent edge.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass
from typing import Any

import networkx as nx
from pydantic import BaseModel, ConfigDict, Field, model_validator

from world import graphs

Edge = tuple[int, int]


class ScheduleError(graphs.GraphError):
    """A schedule that cannot be applied; its message is one line for the user."""


def _tuples(value: Any) -> Any:
    return tuple(_tuples(v) for v in value) if isinstance(value, list) else value


class ScheduleEntry(BaseModel):
    """One change of the communication graph (``[[schedule]]`` in a configuration file)."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)

    at: int = Field(ge=0, description="the tick from which the change holds")
    graph: str | None = Field(None, description="the new graph, as --graph (default: keep the one in force)")
    add: tuple[Edge, ...] = Field((), description="edges (h1, h2) added after 'graph': h1 observes h2")
    remove: tuple[Edge, ...] = Field((), description="edges removed after 'graph' (each must exist)")
    every: int | None = Field(None, ge=1, description="repeat the change every this many ticks")

    @model_validator(mode="before")
    @classmethod
    def _lists_as_tuples(cls, data: Any) -> Any:
        # TOML and JSON write pairs as lists; the model is immutable
        if isinstance(data, dict):
            data = {k: _tuples(v) if k in ("add", "remove") else v for k, v in data.items()}
        return data


@dataclass(frozen=True, eq=False)
class Period:
    index: int
    start: int
    end: int | None  # exclusive; None: to the end of the episode
    graph: nx.DiGraph
    gamma: int

    @property
    def edges(self) -> tuple[Edge, ...]:
        return tuple(sorted(self.graph.edges))


class CommSchedule:
    """The graph in force at every tick: one period for a fixed graph, more under a schedule."""

    def __init__(self, periods: list[Period]) -> None:
        self.periods = tuple(periods)
        self._starts = [p.start for p in periods]
        self.hubs = tuple(sorted(periods[0].graph.nodes))
        self._observed = [{h: frozenset(p.graph.successors(h)) for h in self.hubs} for p in periods]
        self._observers = [{h: frozenset(p.graph.predecessors(h)) for h in self.hubs} for p in periods]

    @classmethod
    def fixed(cls, graph: nx.DiGraph) -> CommSchedule:
        return cls([Period(0, 0, None, graph, graphs.gamma(graph))])

    @classmethod
    def of(cls, graph: nx.DiGraph | CommSchedule) -> CommSchedule:
        return graph if isinstance(graph, CommSchedule) else cls.fixed(graph)

    @property
    def scheduled(self) -> bool:
        """Whether the graph changes during the episode."""
        return len(self.periods) > 1

    def period(self, t: int) -> int:
        """The number of the period tick t lies in."""
        return bisect.bisect_right(self._starts, t) - 1

    def gamma_at(self, t: int) -> int:
        return self.periods[self.period(t)].gamma

    def observed(self, hub: int, period: int) -> frozenset[int]:
        """The hubs whose decisions ``hub`` observes in the period (itself excluded)."""
        return self._observed[period][hub]

    def observers(self, hub: int, period: int) -> frozenset[int]:
        """The hubs that observe ``hub`` in the period (itself excluded)."""
        return self._observers[period][hub]

    def gammas(self, horizon: int) -> list[int]:
        """gamma(G(t)) for t = 0..horizon-1."""
        if not self.scheduled:
            return [self.periods[0].gamma] * horizon
        return [self.gamma_at(t) for t in range(horizon)]


def build(base: nx.DiGraph, entries: tuple[ScheduleEntry, ...], *, horizon: int,
          undirected: bool = False) -> CommSchedule:
    """The schedule of a configuration: its graph from tick 0, then each entry's change."""
    n_hubs = base.number_of_nodes()
    if not entries:
        return CommSchedule.fixed(base)
    ticks: dict[int, int] = {}
    for i, e in enumerate(entries, 1):
        where = f"schedule entry {i} (at = {e.at})"
        if not 1 <= e.at < horizon:
            raise ScheduleError(f"{where}: tick out of range 1..{horizon - 1} (tick 0 is the configuration's graph)")
        if i > 1 and e.at <= entries[i - 2].at:
            raise ScheduleError(f"{where}: ticks must increase (the entry before is at {entries[i - 2].at})")
        for t in range(e.at, horizon, e.every or horizon):
            if t in ticks:
                raise ScheduleError(f"{where}: tick {t} already has entry {ticks[t]} (entries repeat with 'every')")
            ticks[t] = i
    current = base
    periods = [Period(0, 0, None, base, graphs.gamma(base))]
    for t in sorted(ticks):
        i = ticks[t]
        e = entries[i - 1]
        where = f"schedule entry {i} (at = {e.at}" + (f", applied at tick {t})" if t != e.at else ")")
        try:
            g = graphs.build(e.graph, n_hubs, make_undirected=undirected) if e.graph is not None else current.copy()
        except graphs.GraphError as err:
            raise ScheduleError(f"{where}: {err}") from None
        for verb, edges in (("remove", e.remove), ("add", e.add)):
            for a, b in edges:
                for h in (a, b):
                    if not 1 <= h <= n_hubs:
                        raise ScheduleError(f"{where}: {verb} [{a}, {b}]: hub {h} does not exist"
                                            f" (hubs are 1..{n_hubs})")
                if a == b:
                    raise ScheduleError(f"{where}: {verb} [{a}, {b}] is a self-loop (every hub observes itself)")
                if verb == "remove":
                    if not g.has_edge(a, b):
                        raise ScheduleError(f"{where}: remove [{a}, {b}]: no such edge in the graph in force")
                    g.remove_edge(a, b)
                else:
                    g.add_edge(a, b)
        periods[-1] = Period(periods[-1].index, periods[-1].start, t, periods[-1].graph, periods[-1].gamma)
        periods.append(Period(len(periods), t, None, g, graphs.gamma(g)))
        current = g
    last = periods[-1]
    periods[-1] = Period(last.index, last.start, horizon, last.graph, last.gamma)
    return CommSchedule(periods)
