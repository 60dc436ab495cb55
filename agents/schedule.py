"""The turn protocol that maps Algorithm 1's sequential best responses onto hubs.

Algorithm 1 lets idle drones best-respond one after another, in a random order reshuffled every round.
Across hubs this becomes: in round r of tick t, the hubs take turns in a random order, and within its
turn a hub lets its own idle drones respond one after another, in a random order of their own. A hub's
turn only depends on the proposals of the hubs it observes, so consecutive hubs of the order of which
none observes another take their turn at once (a *phase*): the outcome is that of the sequential
order, with fewer message exchanges (under the empty graph a round is one phase, under the complete
graph it is H phases).

Which hubs may share a phase depends on the graph in force at t (:mod:`world.comm_schedule`); the
orders do not. Every order is a pure function of (schedule key, t, r, hub), so each hub process can compute the whole
schedule by itself and the in-process runner and the multi-process deployment agree exactly. The
induced permutation of drones is hub-blocked (drones of one hub are consecutive); its hub order and
the order within each hub are uniformly random.
"""

from __future__ import annotations

import networkx as nx
import numpy as np

from world.comm_schedule import CommSchedule
from world.streams import counter_uniform, counter_uniform_words, pack

_HUB_ORDER, _DRONE_ORDER = 1, 2
_BLOCK = 256  # ticks whose round-1 orders are drawn together (one vectorised hash per block, of drones: per chunk)
_T_LIMIT = 1 << 24  # the counter word's tick field
_FEW = 3  # idle drones drawn one by one (about 1.3 us each; a block of 256 ticks x 16 drones costs about 60 us)
_CHUNK = 16  # drones per block of draws
_GROUPED: dict[tuple, dict] = {}


class TurnSchedule:
    def __init__(self, graph: nx.DiGraph | CommSchedule, key: int) -> None:
        self._comm = CommSchedule.of(graph)
        self._hubs = list(self._comm.hubs)
        self._key = key
        self._phases: dict[tuple[int, int], tuple[tuple[int, ...], ...]] = {}
        self._orders: dict[tuple[int, int], tuple[tuple[int, ...], dict[int, int]]] = {}
        # per period, per hub order: its phases and each hub's place (shared by the schedules of one graph)
        self._grouped = [_GROUPED.setdefault(p.edges, {}) for p in self._comm.periods]
        self._hub_draws: dict[int, list[tuple[int, ...]]] = {}  # round 1's, per block of ticks
        self._drone_draws: dict[tuple[int, int], np.ndarray] = {}  # round 1's, per block of ticks and chunk of drones
        self._rows_at = -1  # the last tick asked for chunks' draws, and those draws
        self._rows: dict[int, list[float]] = {}

    def _block(self, t: int, field: int, ids: list[int]) -> np.ndarray:
        """Round 1's (ticks, ids) uniforms of the block of ticks holding tick t: entry [s, i] is
        ``counter_uniform(key, pack(field, 1, ids[i], t0 + s))``."""
        pack(field, 1, max(ids), t)  # the counter's range check
        t0 = t - t % _BLOCK
        steps = np.arange(t0, min(t0 + _BLOCK, _T_LIMIT), dtype=np.uint64)
        words = (np.uint64(field << 56 | 1 << 44) | (np.asarray(ids, dtype=np.uint64) << np.uint64(24))[None, :]
                 | steps[:, None])
        return counter_uniform_words(self._key, words)

    def phases(self, t: int, r: int) -> tuple[tuple[int, ...], ...]:
        """The hubs' turns in round r of tick t, grouped into phases that may run at once."""
        cached = self._phases.get((t, r))
        if cached is None:
            order = self._hub_order(t, r)
            k = self._comm.period(t) if self._comm.scheduled else 0
            grouped = self._grouped[k].get(order)
            if grouped is None:
                grouped = self._grouped[k][order] = (self._group(order, k),
                                                     (order, {h: i for i, h in enumerate(order)}))
            cached = self._phases[(t, r)] = grouped[0]
            self._orders[(t, r)] = grouped[1]
        return cached

    def _hub_order(self, t: int, r: int) -> tuple[int, ...]:
        """The hubs sorted by their draw for (t, r) (a stable sort: equal draws keep hub order). Round
        1's orders are drawn for a block of ticks at once; a later round's, which few ticks have, for
        its tick alone, one hub after another (the same bits: cheaper than numpy for a few hubs)."""
        if r > 1:
            key = self._key
            return tuple(sorted(self._hubs, key=lambda h: counter_uniform(key, pack(_HUB_ORDER, r, h, t))))
        block = self._hub_draws.get(t // _BLOCK)
        if block is None:
            hubs = np.array(self._hubs)
            block = self._hub_draws[t // _BLOCK] = [
                tuple(row)
                for row in hubs[np.argsort(self._block(t, _HUB_ORDER, self._hubs), axis=1, kind="stable")].tolist()]
        return block[t % _BLOCK]

    def _group(self, order: tuple[int, ...], period: int) -> tuple[tuple[int, ...], ...]:
        observes = self._comm.observed
        phases: list[list[int]] = []
        for h in order:
            current = phases[-1] if phases else None
            if current is not None and not any(
                g in observes(h, period) or h in observes(g, period) for g in current
            ):
                current.append(h)
            else:
                phases.append([h])
        return tuple(tuple(p) for p in phases)

    def hub_order(self, t: int, r: int) -> tuple[int, ...]:
        return self.positions(t, r)[0]

    def positions(self, t: int, r: int) -> tuple[tuple[int, ...], dict[int, int]]:
        """Round r's hub order and each hub's place in it."""
        cached = self._orders.get((t, r))
        if cached is None:
            self.phases(t, r)
            cached = self._orders[(t, r)]
        return cached

    def drone_order(self, t: int, r: int, drones) -> list[int]:
        """The order in which a hub's idle drones respond in round r of tick t, by each drone's draw (the
        same bits however drawn). A few drones draw one after another; round 1 of a hub with more idle
        drones than _FEW reads blocks of draws, each for a block of ticks and _CHUNK consecutive
        drones, drawn at once when first read (most turns have one idle drone or a few, where a block
        would mostly be thrown away; a hub's drones have consecutive numbers, so it reads few chunks)."""
        if len(drones) < 2:
            return list(drones)
        if r == 1 and len(drones) > _FEW:
            rows = self._draw_rows(t, drones)
            return sorted(drones, key=lambda d: rows[d // _CHUNK][d % _CHUNK])
        key = self._key
        return sorted(drones, key=lambda d: counter_uniform(key, pack(_DRONE_ORDER, r, d, t)))

    def _draw_rows(self, t: int, drones) -> dict[int, list[float]]:
        """Round 1's draws at tick t of the chunks of drones holding these (chunk c: drones
        c * _CHUNK and on), kept for the tick's other turns."""
        if self._rows_at != t:
            self._rows_at, self._rows = t, {}
        rows = self._rows
        for c in {d // _CHUNK for d in drones}:
            if c not in rows:
                at = (t // _BLOCK, c)
                block = self._drone_draws.get(at)
                if block is None:
                    drawn = list(range(c * _CHUNK, (c + 1) * _CHUNK))
                    block = self._drone_draws[at] = self._block(t, _DRONE_ORDER, drawn)
                rows[c] = block[t % _BLOCK].tolist()
        return rows
