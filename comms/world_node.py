"""``mrta world``: the world as a process on Zenoh, owning the clock and the physics.

It runs :func:`world.clock.run_world` (the loop the in-process runner runs) over a Zenoh transport:
reports go to ``P/world/tick/<h>``, proposals come back from ``P/hub/*/proposal``. It waits for every
hub before the first tick, then in lockstep for every hub's proposal of each round, up to a timeout
per round; a hub that misses it is taken as proposing nothing for that round (and named on stderr).
In realtime mode ticks are also paced by the wall clock.
"""

from __future__ import annotations

import json
import math
import queue
import sys
import time

from agents.registry import make_policy
from comms import setup, wire
from comms.acl import WORLD, hub_role
from comms.messages import Commit, Proposal, TickReport
from comms.node import Node
from world.clock import run_world
from world.config import SimulationConfig
from world.viz import hubs_geojson, tick_geojson
from world.world import EpisodeResult, PackageOutcome


class Stopped(Exception):
    """The process was asked to stop (SIGINT/SIGTERM)."""


class ZenohTransport:
    def __init__(self, node: Node, hubs: list[int], trial: int, *, round_timeout: float, stop,
                 realtime: float | None = None) -> None:
        self.node = node
        self.hubs = hubs
        self.trial = trial
        self.round_timeout = round_timeout
        self.realtime = realtime
        self._stop = stop
        self._inbox: queue.Queue[wire.ProposalMsg] = queue.Queue()
        self._heard: dict[tuple[int, int], dict[int, Proposal]] = {}
        self._started = time.monotonic()
        self.missed: list[tuple[int, int, int]] = []  # (t, round, hub) whose proposal never came

    def receive(self, key: str, msg: wire.Wire) -> None:
        if isinstance(msg, wire.ProposalMsg) and msg.trial == self.trial:
            self._inbox.put(msg)

    def send_reports(self, reports: list[TickReport]) -> None:
        if self.realtime:
            due = self._started + reports[0].t * self.realtime
            while (wait := due - time.monotonic()) > 0:
                if self._stop.wait(min(wait, 0.2)):
                    raise Stopped
        for report in reports:
            self.node.publish(self.node.keys.tick(report.hub), wire.TickReportMsg.of(self.trial, report))

    def proposals(self, t: int, r: int) -> dict[int, Proposal]:
        heard = self._heard.setdefault((t, r), {})
        deadline = time.monotonic() + self.round_timeout
        while len(heard) < len(self.hubs):
            if self._stop.is_set():
                raise Stopped
            try:
                msg = self._inbox.get(timeout=min(0.2, max(deadline - time.monotonic(), 0.001)))
            except queue.Empty:
                if time.monotonic() >= deadline:
                    for h in self.hubs:
                        if h not in heard:
                            self.missed.append((t, r, h))
                            print(f"world: no proposal from hub {h} for tick {t} round {r}", file=sys.stderr)
                            heard[h] = Proposal(t, r, h, (), False, 0.0)
                continue
            if msg.hub in self.hubs:
                self._heard.setdefault((msg.t, msg.round), {}).setdefault(msg.hub, msg.core())
        self._heard.pop((t, r - 1), None)
        return dict(heard)

    def next_round(self, t: int, r: int) -> None:
        self.node.publish(self.node.keys.round, wire.RoundMsg(trial=self.trial, t=t, round=r))

    def commit(self, commit: Commit) -> None:
        self.node.publish(self.node.keys.commit, wire.CommitMsg(trial=self.trial, t=commit.t, rounds=commit.rounds))


def results_msg(trial: int, r: EpisodeResult) -> wire.ResultsMsg:
    return wire.ResultsMsg(
        trial=trial, packages=r.packages, delivered=r.delivered, wasted_trips=r.wasted_trips,
        too_late_arrivals=r.too_late_arrivals, dispatches=r.dispatches, rejected=r.rejected,
        outcomes=tuple(wire.OutcomeMsg(task=o.task, delivered=o.delivered, drone=o.drone,
                                       time=o.time if o.delivered else None) for o in r.outcomes),
        step_times=tuple(r.step_times), rounds=tuple(r.rounds), wall_time=r.wall_time,
    )


def episode_result(msg: wire.ResultsMsg) -> EpisodeResult:
    """The world's accounting, back from its message."""
    return EpisodeResult(
        packages=msg.packages, delivered=msg.delivered, wasted_trips=msg.wasted_trips,
        too_late_arrivals=msg.too_late_arrivals, dispatches=msg.dispatches, rejected=msg.rejected,
        outcomes=tuple(PackageOutcome(o.task, o.delivered, o.drone, o.time if o.time is not None else math.nan)
                       for o in msg.outcomes),
        step_times=list(msg.step_times), rounds=list(msg.rounds), wall_time=msg.wall_time,
    )


def wait_for_roles(node: Node, needed: set[str], timeout: float, stop) -> None:
    deadline = time.monotonic() + timeout
    while not needed <= (alive := node.alive_roles()):
        if stop.is_set():
            raise Stopped
        if time.monotonic() > deadline:
            raise TimeoutError(f"world: still waiting for {', '.join(sorted(needed - alive))} after {timeout:.0f} s")
        time.sleep(0.05)


def main(conf: dict, run: str, config: SimulationConfig, stop, *, wait_for: set[str] = frozenset(),
         start_timeout: float = 60.0, round_timeout: float = 10.0, realtime: float | None = None,
         viz: bool = True) -> int:
    """Run config.trials trials; print one ResultsMsg JSON line per trial on stdout."""
    node = Node(conf, wire.Keys(run), WORLD)
    hubs = list(range(1, config.depots + 1))
    try:
        wait_for_roles(node, {hub_role(h) for h in hubs} | set(wait_for), start_timeout, stop)
        transport: ZenohTransport | None = None

        def receive(key: str, msg: wire.Wire) -> None:
            if transport is not None:
                transport.receive(key, msg)

        node.subscribe(node.keys.hubs_all, receive)
        node.announce()
        max_rounds = make_policy(config).max_rounds
        scenario = setup.scenario(config)
        node.publish(node.keys.info, wire.RunInfo(
            run=run, config=config.model_dump_json(), hubs=tuple(map(tuple, scenario.hubs.tolist())),
            edges=tuple(sorted(config.comm_graph().edges))))
        if viz:
            node.publish(node.keys.viz_hubs, wire.GeoJSON(geojson=json.dumps(
                hubs_geojson(scenario.hubs, scenario.sensing_radius_km))))
        for trial in range(config.trials):
            transport = ZenohTransport(node, hubs, trial, round_timeout=round_timeout, stop=stop,
                                       realtime=realtime)
            world = setup.world(config, trial)
            node.publish(node.keys.start, wire.EpisodeStart(trial=trial, horizon=config.horizon))

            def on_tick(t: int, world=world, trial=trial) -> None:
                if viz:
                    node.publish(node.keys.viz_map, wire.GeoJSON(geojson=json.dumps(tick_geojson(world, t))))
                print(f"tick {trial} {t}", flush=True)

            started = time.perf_counter()
            result = run_world(world, transport, config.horizon, max_rounds, on_tick=on_tick)
            result.wall_time = time.perf_counter() - started
            msg = results_msg(trial, result)
            node.publish(node.keys.results, msg)
            print(msg.model_dump_json(), flush=True)
        return 0
    except Stopped:
        print("world: stopped", file=sys.stderr)
        return 130
    finally:
        node.close()
