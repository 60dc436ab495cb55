"""``mrta analyze``: a run's results and costs from its recording alone.

Every figure is read through :meth:`Recording.of`: only messages on a key that carries their kind
(results only from the world's results key, a hub's proposals only from its own key).
Results come from the world's own accounting (its ``ResultsMsg`` per trial) through the same summary
``mrta run`` prints; per hub, the deliveries (the world's outcomes, by the delivering drone's hub),
the wasted trips and dispatches (from the reports and the final proposals), and the planning time
per step; IBR's rounds per tick (the commits); and the communication cost: messages and bytes per
kind of message and per graph edge (a hub's status or proposal counts once for every hub that
observes it, which is what the router delivers; the world's reports count on the edge world -> hub).
Under a graph schedule the per-edge costs are also split by graph period (a hub's message by its key's
period, the world's by the tick it carries), each period with its edges and gamma.
"""

from __future__ import annotations

import json
from collections import Counter, defaultdict
from typing import Any

import numpy as np

from agents.registry import spec
from comms.bus import wire
from comms.recording.read import Recording
from world.comm_schedule import CommSchedule
from world.summary import batch_output
from world.world import drone_hubs


def _edge_costs(by_edge: Counter, bytes_edge: Counter) -> dict[str, Any]:
    return {
        "by_edge": [{"from": a, "to": b, "messages": n, "bytes": bytes_edge[(a, b)]}
                    for (a, b), n in sorted(by_edge.items())],
        "hub_to_hub_messages": sum(n for (a, b), n in by_edge.items() if a != "world" and b != "world"),
        "hub_to_hub_bytes": sum(n for (a, b), n in bytes_edge.items() if a != "world" and b != "world"),
    }


def communication(rec: Recording, edges: list[tuple[int, int]], hubs: list[int],
                  comm: CommSchedule | None = None) -> dict[str, Any]:
    """Messages and bytes per kind and per edge; with a graph schedule, per edge in each period too."""
    schedule = comm if comm is not None and comm.scheduled else None
    periods = schedule.periods if schedule is not None else ()
    observers = defaultdict(list)
    for h, g in edges:
        observers[g].append(h)
    by_kind: dict[str, list[int]] = defaultdict(lambda: [0, 0])
    by_edge: Counter[tuple[str, str]] = Counter()
    bytes_edge: Counter[tuple[str, str]] = Counter()
    split: list[tuple[Counter[tuple[str, str]], Counter[tuple[str, str]]]] = [
        (Counter(), Counter()) for _ in periods]  # per period: messages, bytes per edge

    def count(a: str, b: str, size: int, period: int | None) -> None:
        by_edge[(a, b)] += 1
        bytes_edge[(a, b)] += size
        if period is not None:
            split[period][0][(a, b)] += 1
            split[period][1][(a, b)] += size

    names = {str(h): h for h in hubs}
    for m in rec.messages:
        size = len(m.data)
        by_kind[m.schema][0] += 1
        by_kind[m.schema][1] += size
        key = wire.Keys.parse(m.topic)
        if key is None:
            continue
        period, kind = key.period, wire.KINDS.get(key.path)
        if period is not None and period >= len(periods):
            continue  # a key of no period of this schedule: the router let nobody hear it
        if schedule is not None and period is None and m.schema != wire.RAW and key.path[0] == "world":
            t = json.loads(m.data).get("t")
            period = schedule.period(t) if isinstance(t, int) else None
        if kind in (wire.HubStatusMsg, wire.ProposalMsg) and key.hub in names:
            j = names[key.hub]
            for h in (sorted(schedule.observers(j, period)) if schedule is not None and period is not None
                      else observers[j]):
                count(f"hub{j}", f"hub{h}", size, period)
            count(f"hub{j}", "world", size, period)
        elif kind is wire.TickReportMsg and key.hub in names:
            count("world", f"hub{key.hub}", size, period)
        elif kind in (wire.EpisodeStart, wire.RoundMsg, wire.CommitMsg):
            for h in hubs:
                count("world", f"hub{h}", size, period)
    out: dict[str, Any] = {"by_kind": {k: {"messages": n, "bytes": b} for k, (n, b) in sorted(by_kind.items())}}
    out |= _edge_costs(by_edge, bytes_edge)
    if schedule is not None:
        out["by_period"] = [{"period": p.index, "from": p.start, "to": p.end, "gamma": p.gamma,
                             "edges": [list(e) for e in p.edges]} | _edge_costs(*split[p.index]) for p in periods]
    return out


def analyze(rec: Recording) -> dict[str, Any]:
    config = rec.config()
    info = rec.info()
    hubs = list(range(1, config.depots + 1))
    hub_of = drone_hubs(config.drones, len(hubs))
    results = {msg.trial: msg for _, msg in rec.of(wire.ResultsMsg)}
    complete_trials = [results[t].core() for t in sorted(results)]
    out: dict[str, Any] = {}
    if complete_trials:
        out = batch_output(config.model_copy(update={"trials": len(complete_trials)}), complete_trials,
                           sum(r.wall_time for r in complete_trials), iterative=spec(config.policy).iterative)
        out.pop("wall_time_s")
    per_hub: dict[int, defaultdict[str, float]] = {h: defaultdict(int) for h in hubs}
    for r in complete_trials:
        for o in r.outcomes:
            if o.delivered and 0 <= o.drone < len(hub_of):
                per_hub[hub_of[o.drone]]["delivered"] += 1
    for _, msg in rec.of(wire.TickReportMsg):
        for a in msg.arrivals if msg.hub in per_hub else ():
            per_hub[msg.hub]["wasted_trips_reported" if a.outcome == "found-done" else
                         "deliveries_reported" if a.outcome == "delivered" else "too_late_reported"] += 1
    final_round = {(m.trial, m.t): m.rounds for _, m in rec.of(wire.CommitMsg)}
    planning: dict[int, dict[tuple[int, int], float]] = {h: defaultdict(float) for h in hubs}
    for _, p in rec.of(wire.ProposalMsg):
        if p.hub not in planning:
            continue
        planning[p.hub][(p.trial, p.t)] += p.planning_s
        if final_round.get((p.trial, p.t)) == p.round:
            per_hub[p.hub]["dispatches"] += len(p.choices)
    for h in hubs:
        steps = np.array(list(planning[h].values()))
        per_hub[h]["planning_mean_s"] = float(steps.mean()) if steps.size else 0.0
        per_hub[h]["planning_max_s"] = float(steps.max()) if steps.size else 0.0
    rounds = np.array(list(final_round.values()))
    out["trials_recorded"] = len(complete_trials)
    out["hubs"] = {str(h): dict(per_hub[h]) for h in hubs}
    out["rounds_per_tick"] = {"ticks": int(rounds.size), "mean": float(rounds.mean()) if rounds.size else None,
                              "max": int(rounds.max()) if rounds.size else None,
                              "histogram": {str(k): int(v) for k, v in sorted(Counter(rounds.tolist()).items())}}
    assert info is not None  # config() refused a recording without one
    out["communication"] = communication(rec, [(a, b) for a, b in info.edges], hubs, config.comm_schedule())
    out["recording"] = {"path": str(rec.path), "messages": len(rec.messages), "complete": rec.complete,
                        "unreadable": rec.unreadable, "problem": rec.problem,
                        "raw_messages": sum(1 for m in rec.messages if m.schema == wire.RAW)}
    return out
