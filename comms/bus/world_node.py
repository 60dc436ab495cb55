"""``mrta world``: the world as a process on Zenoh, owning the clock and the physics.

It runs :func:`world.clock.run_world` (the loop the in-process runner runs) over a Zenoh transport:
reports go to ``P/world/tick/<h>``, proposals come back from ``P/hub/*/proposal``. It waits for every
hub before the first tick, then in lockstep for the proposals of every hub taking part (see
:class:`ZenohTransport` for dead, silent and returning hubs). In realtime mode ticks are also paced
by the wall clock. Under a graph schedule it announces each period on ``P/world/graph`` as it begins.
"""

from __future__ import annotations

import gc
import json
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Set as AbstractSet
from multiprocessing.connection import Connection

import zenoh

from agents import setup
from agents.policy import withholds
from agents.registry import make_policy
from comms.bus import wire
from comms.bus.acl import WORLD, hub_role
from comms.bus.node import Node
from world.clock import run_world
from world.config import SimulationConfig
from world.messages import Commit, Proposal, TickReport
from world.quiet import Quiet
from world.viz import MapChanges, MapFeed, MapMirror, hubs_geojson
from world.world import drone_hubs, impossible_proposal


class Stopped(Exception):
    """The process was asked to stop (SIGINT/SIGTERM)."""


class Liveness:
    """Which hubs hold a liveliness token: seeded by a liveliness query (every token that exists now),
    then kept by a liveliness subscriber (tokens vanish at once when a process dies). A hub counts as
    dead only once its token was seen and then vanished: one whose token has not arrived yet is not
    dead. When every token vanishes together (the router restarted, or the world lost it) that is an
    outage, not deaths: the hubs come back one by one as they reconnect, and none of them is dead
    meanwhile. ``heard_at`` is when a token last appeared (a hub could be heard from then on)."""

    def __init__(self, node: Node, hubs: list[int]) -> None:
        self.alive: set[int] = set()
        self.returned: set[int] = set()  # hubs whose token came back after it had gone
        self._gone: set[int] = set()
        self._outage: set[int] = set()  # gone with every other: not dead
        self._lock = threading.Lock()
        self._hubs = set(hubs)
        self._keys = node.keys
        self.heard_at = time.monotonic()
        liveliness = node.session.liveliness()
        self._subscriber = liveliness.declare_subscriber(node.keys.alive_all, self.on_sample, history=True)
        for reply in liveliness.get(node.keys.alive_all, timeout=2.0):
            if reply.ok:
                self.on_token(str(reply.ok.key_expr), True)

    def on_sample(self, sample) -> None:
        self.on_token(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

    def on_token(self, key: str, present: bool) -> None:
        role = self._keys.role_of(key) or ""
        if not role.startswith("hub") or not role[3:].isdigit() or int(role[3:]) not in self._hubs:
            return
        h = int(role[3:])
        with self._lock:
            if present:
                self.alive.add(h)
                self.heard_at = time.monotonic()
                self._outage.discard(h)
                if h in self._gone:
                    self._gone.discard(h)
                    self.returned.add(h)
            elif h in self.alive:
                self.alive.discard(h)
                self._gone.add(h)
                if not self.alive:
                    self._outage = set(self._gone)

    def dead(self) -> set[int]:
        """Hubs whose token vanished while some other hub holds one, outside an outage."""
        with self._lock:
            return self._gone - self._outage if self.alive else set()

    def take_returned(self) -> set[int]:
        with self._lock:
            back, self.returned = self.returned, set()
            return back


class ZenohTransport:
    """Lockstep over Zenoh, robust to dead, silent and restarted hubs and to a router restart:

    - a hub that cannot plan at a tick takes no turn in it: the world and its observers (told by
      the ``quiet`` field) do not wait for it (:class:`Quiet`), and a report that would tell it
      nothing is not sent (:meth:`Quiet.withheld`, under a policy that :func:`withholds`);
    - a hub without a liveliness token, or silent past ``round_timeout``, is out of the tick: the
      world and the other hubs (told by the ``absent`` field) stop waiting for it; its idle drones
      wait, its drones in flight still land and deliver (that is the world's physics);
    - a hub that comes back is sent a resync report (the packages it senses now, and those already
      attempted by it or the hubs it observes) and takes part again;
    - when nothing arrives for ``retransmit`` seconds the world sends its last message again (the
      tick's reports, or the round) and every hub answers with its last proposal, so messages lost
      while the router restarted are made good; proposals are kept per (tick, round, hub) and
      the first one kept, and each tick is dispatched once, so nothing is applied twice.

    What a proposal says is checked (its hub's own distinct drones, this tick and round, this trial)
    and its planning time bounded by what the world measured (from the round's start to the
    proposal's arrival): a hub's figure can make a step look no slower than it was.
    """

    def __init__(self, node: Node, liveness: Liveness, config: SimulationConfig, trial: int, world, *,
                 withhold: bool, round_timeout: float, stop, realtime: float | None = None,
                 retransmit: float = 0.5) -> None:
        """``withhold``: whether reports that tell a resting hub nothing are withheld (the policy's
        :func:`agents.policy.withholds`)."""
        self.node = node
        self.liveness = liveness
        self.hubs = list(range(1, config.depots + 1))
        self.graph = config.comm_schedule()
        self.hub_of = world.hub_of
        self.world = world
        self.trial = trial
        self.round_timeout = round_timeout
        self.retransmit = retransmit
        self.realtime = realtime
        self._stop = stop
        self._cv = threading.Condition()
        # guarded by _cv: the proposals of the current (tick, round), who of the silent spoke again
        self._heard: dict[int, Proposal] = {}
        self._spoke: set[int] = set()
        self._t = -1
        self._round = 1
        self._since = time.monotonic()  # when the current round began
        self._started = time.monotonic()
        self.absent: set[int] = set()
        self._quiet = Quiet(self.graph, self.hubs, withhold=withhold)
        self._quiet_now: set[int] = set()  # hubs that cannot plan this tick: not waited for
        self._silent: set[int] = set()
        self._resync: set[int] = set()
        self._reports: list[wire.TickReportMsg] = []
        self._previous: wire.CommitMsg | None = None
        self.clamped = 0  # planning times above what the world measured
        self.events: list[str] = []  # what happened to whom, for the run's log

    def _note(self, text: str) -> None:
        self.events.append(text)
        print(f"world: {text}", file=sys.stderr, flush=True)

    def receive(self, key: str, msg: wire.Wire) -> None:
        """A hub's proposal (its key and kind already checked by the node)."""
        if not isinstance(msg, wire.ProposalMsg):
            return
        if msg.trial != self.trial or msg.hub not in self.hubs:
            self.node.reject(key, f"proposal of hub {msg.hub}, trial {msg.trial}: not a hub of this trial")
            return
        why = impossible_proposal(msg.hub, msg.choices, self.hub_of)
        if why is not None:
            self.node.reject(key, why)
            return
        if wire.Keys.period_of(key) != (self.graph.period(msg.t) if self.graph.scheduled else None):
            self.node.reject(key, f"proposal of tick {msg.t} on the key of period {wire.Keys.period_of(key)}")
            return
        with self._cv:
            if msg.hub in self._silent:  # late, but alive: the loop lets it back in (resynced)
                self._spoke.add(msg.hub)
                self._cv.notify()
            if msg.t == self._t and msg.round == self._round:
                if msg.hub not in self._heard:
                    elapsed = time.monotonic() - self._since
                    planning = msg.planning_s
                    if planning > elapsed:
                        planning = elapsed
                        self.clamped += 1
                    self._heard[msg.hub] = msg.core()._replace(choices=tuple(sorted(msg.choices)),
                                                               planning_s=planning)
                    self._cv.notify()
            elif msg.t != self._t or msg.round > self._round:
                if msg.hub not in self._silent:
                    self.node.reject(key, f"stale: proposal for tick {msg.t} round {msg.round} "
                                          f"during tick {self._t} round {self._round}")
            # else a copy of an earlier round of this tick (an answer to a retransmission): decided already

    def _begin(self, t: int, r: int) -> None:
        with self._cv:
            self._t, self._round, self._since = t, r, time.monotonic()
            self._heard = {}

    def send_reports(self, reports: list[TickReport]) -> None:
        t = reports[0].t
        if self.realtime:
            due = self._started + t * self.realtime
            while (wait := due - time.monotonic()) > 0:
                if self._stop.wait(min(wait, 0.2)):
                    raise Stopped
        self._begin(t, 1)
        if self.graph.scheduled and self.graph.periods[self.graph.period(t)].start == t:
            period = self.graph.periods[self.graph.period(t)]
            self.node.publish(self.node.keys.graph, wire.GraphChangeMsg(
                trial=self.trial, t=t, period=period.index, edges=period.edges, gamma=period.gamma))
        dead = self.liveness.dead()
        for h in self.liveness.take_returned() & set(self.hubs):
            self._note(f"hub {h} is back at tick {t}: resync")
            self._resync.add(h)
            with self._cv:
                self._silent.discard(h)
        gone = dead - self.absent
        if gone:
            self._note(f"hub(s) {sorted(gone)} gone at tick {t}")
        self.absent = dead | self._silent
        sent = []
        for report in reports:
            h = report.hub
            if h in self._resync and h not in self.absent:
                report = self.world.resync(report)
                self._resync.discard(h)
                self._quiet.forget(h)
            sent.append(report)
        withheld = self._quiet.withheld(sent, self.absent)
        self._quiet_now, quiet = self._quiet.tick(sent)
        absent = tuple(sorted(self.absent))
        msgs = [wire.TickReportMsg.of(self.trial, report._replace(absent=absent), previous=self._previous,
                                      quiet=quiet.get(report.hub, ())) for report in sent
                if report.hub not in withheld]
        self._reports = msgs
        self._send_reports()

    def _send_reports(self) -> None:
        for msg in self._reports:
            self.node.publish(self.node.keys.tick(msg.hub), msg)

    def _announce(self, t: int, r: int) -> None:
        self.node.publish(self.node.keys.round, wire.RoundMsg(trial=self.trial, t=t, round=r,
                                                              absent=tuple(sorted(self.absent))))

    def proposals(self, t: int, r: int) -> dict[int, Proposal]:
        started = last = time.monotonic()
        seen = 0
        hubs = set(self.hubs) - self._quiet_now
        while True:
            if self._stop.is_set():
                raise Stopped
            with self._cv:
                if not self._spoke and len(self._heard) == seen and hubs - self.absent - set(self._heard):
                    self._cv.wait(0.05)
                heard = dict(self._heard)
                spoke, self._spoke = self._spoke, set()
                for h in sorted(spoke & self._silent):
                    self._note(f"hub {h} speaks again at tick {t}: resync")
                    self._silent.discard(h)
                    self._resync.add(h)
            if not hubs - self.absent - set(heard):
                return {h: p for h, p in heard.items() if h in hubs and h not in self.absent}
            now = time.monotonic()
            if len(heard) > seen:
                seen, last = len(heard), now
                continue
            dead = self.liveness.dead() - self.absent
            # silence counts from when a hub could last have been heard: not through an outage
            waited = now - max(started, self.liveness.heard_at)
            late = (hubs - self.absent - set(heard)
                    if waited > self.round_timeout and self.liveness.alive else set())
            if dead or late:
                if late:
                    self._note(f"hub(s) {sorted(late)} silent for {self.round_timeout:g} s at tick {t} round {r}")
                    with self._cv:
                        self._silent |= late
                if dead:
                    self._note(f"hub(s) {sorted(dead)} gone at tick {t} round {r}")
                self.absent |= dead | late
                self._announce(t, r)
            elif now - last > self.retransmit:
                last = now
                self._send_reports() if r == 1 else self._announce(t, r)

    def next_round(self, t: int, r: int) -> None:
        self._begin(t, r)
        self._announce(t, r)

    def commit(self, commit: Commit) -> None:
        msg = wire.CommitMsg.of(self.trial, commit._replace(absent=tuple(sorted(self.absent))))
        self._previous = msg
        self.node.publish(self.node.keys.commit, msg)


class MapTopic:
    """Each tick's map (``P/world/viz/map``), built in a process of its own and published, in order,
    from a thread of the world's: the loop only hands over what changed in the world at the tick
    (:class:`MapFeed`, a few small tuples), and the builder (:class:`MapMirror`) makes the text while
    the loop goes on. Built on a thread of the loop's process, the map held the interpreter's lock
    that the loop and its subscriber needed (the loop ran at two thirds of its pace without maps).

    The builder is forked before the world's session opens (a fork copies no Zenoh threads then);
    if it fails, the maps stop and the run goes on. :meth:`flush` waits until every map handed over
    is published."""

    def __init__(self, hub_of: list[int]) -> None:
        self._hub_of = hub_of
        to_builder, self._to = multiprocessing.Pipe(duplex=False)
        self._from, from_builder = multiprocessing.Pipe(duplex=False)
        self._pid = os.fork()
        if self._pid == 0:  # the builder
            code = 1
            try:
                signal.signal(signal.SIGINT, signal.SIG_DFL)
                signal.signal(signal.SIGTERM, signal.SIG_DFL)
                self._to.close()
                self._from.close()
                _build_maps(to_builder, from_builder)
                code = 0
            finally:
                os._exit(code)
        to_builder.close()
        from_builder.close()
        self._feed = MapFeed()
        self._done = threading.Condition()
        self._handed = self._published = 0
        self._ended = False
        self._thread: threading.Thread | None = None

    def start(self, node: Node) -> None:
        """Publish the maps on ``node`` from now on."""
        self._node = node
        self._thread = threading.Thread(target=self._publish, name="map", daemon=True)
        self._thread.start()

    def begin(self, world) -> None:
        """A trial begins with this world."""
        self._feed = MapFeed()
        self._hand(("trial", world.hub_locations, self._hub_of, world.tasks))

    def tick(self, world, t: int) -> None:
        if self._hand(self._feed(world, t)):
            with self._done:
                self._handed += 1

    def _hand(self, item) -> bool:
        if self._ended:
            return False
        try:
            self._to.send(item)
            return True
        except OSError:  # the builder is gone: said by the thread
            return False

    def _publish(self) -> None:
        schema = wire.schema_name_of(wire.GeoJSON)
        while True:
            try:
                payload = self._from.recv_bytes()
            except (EOFError, OSError):
                break
            try:
                self._node.put(self._node.keys.viz_map, payload, schema)
            except (zenoh.ZError, ValueError) as e:  # a lost map must not stop the maps after it
                print(f"world: a map not published: {e}", file=sys.stderr, flush=True)
            with self._done:
                self._published += 1
                self._done.notify_all()
        with self._done:
            if not self._ended:
                print("world: the map builder ended: no more maps", file=sys.stderr, flush=True)
            self._ended = True
            self._done.notify_all()

    def flush(self) -> None:
        with self._done:
            self._done.wait_for(lambda: self._ended or self._published >= self._handed)

    def close(self) -> None:
        with self._done:
            if self._published < self._handed:
                self._done.wait_for(lambda: self._ended or self._published >= self._handed, timeout=2.0)
            self._ended = True
        self._to.close()  # the builder ends once it has read the rest
        if self._thread is not None:
            self._thread.join(2.0)
        self._from.close()
        deadline = time.monotonic() + 2.0
        while os.waitpid(self._pid, os.WNOHANG) == (0, 0):
            if time.monotonic() > deadline:  # stuck: it must not keep the world from ending
                os.kill(self._pid, signal.SIGKILL)
                os.waitpid(self._pid, 0)
                break
            time.sleep(0.01)


def _build_maps(changes: Connection, maps: Connection) -> None:
    """In the builder: a trial's packages and hubs, then its changes tick by tick, each answered
    with its map's message, until the world closes the pipe."""
    mirror: MapMirror | None = None
    while True:
        try:
            item = changes.recv()
        except EOFError:
            return
        if isinstance(item, MapChanges):
            assert mirror is not None
            maps.send_bytes(wire.GeoJSON.payload_quoted(mirror(item)))
        else:
            _, hubs, hub_of, tasks = item
            mirror = MapMirror(hubs, hub_of, tasks, quoted=True)


def wait_for_roles(node: Node, needed: set[str], timeout: float, stop) -> None:
    deadline = time.monotonic() + timeout
    while not needed <= (alive := node.alive_roles()):
        if stop.is_set():
            raise Stopped
        if time.monotonic() > deadline:
            raise TimeoutError(f"world: still waiting for {', '.join(sorted(needed - alive))} after {timeout:.0f} s")
        time.sleep(0.05)


def main(conf: dict | zenoh.Config, run: str, config: SimulationConfig, stop, *,
         wait_for: AbstractSet[str] = frozenset(), start_timeout: float = 60.0, round_timeout: float = 10.0,
         realtime: float | None = None, viz: bool = True, spare: int | None = None) -> int:
    """Run config.trials trials; print one ResultsMsg JSON line per trial on stdout."""
    hubs = list(range(1, config.depots + 1))
    maps = MapTopic(drone_hubs(config.drones, config.depots)) if viz else None  # before the session opens
    node: Node | None = None
    try:
        node = Node(conf, wire.Keys(run), WORLD, spare=spare, stop=stop)
        # what the first trial needs, made while the other roles start
        policy = make_policy(config)
        scenario = setup.scenario(config)
        first = setup.world(config, 0)
        wait_for_roles(node, {hub_role(h) for h in hubs} | set(wait_for), start_timeout, stop)
        transport: ZenohTransport | None = None

        def receive(key: str, msg: wire.Wire) -> None:
            if transport is not None:
                transport.receive(key, msg)

        node.subscribe(node.keys.hubs_all, receive)
        liveness = Liveness(node, hubs)
        gc.freeze()  # as a hub does once it is set up (comms.bus.hub_node.main)
        node.announce()
        node.publish(node.keys.info, wire.RunInfo(
            run=run, config=config.model_dump_json(), hubs=tuple(map(tuple, scenario.hubs.tolist())),
            edges=tuple(sorted(config.comm_graph().edges))))
        if maps is not None:
            node.publish(node.keys.viz_hubs, wire.GeoJSON(geojson=json.dumps(
                hubs_geojson(scenario.hubs, scenario.sensing_radius_km))))
            maps.start(node)
        for trial in range(config.trials):
            world = first if trial == 0 else setup.world(config, trial)
            transport = ZenohTransport(node, liveness, config, trial, world, withhold=withholds(policy),
                                       round_timeout=round_timeout, stop=stop, realtime=realtime)
            node.publish(node.keys.start, wire.EpisodeStart(trial=trial, horizon=config.horizon))
            if maps is not None:
                maps.begin(world)

            def on_tick(t: int, world=world, trial=trial) -> None:
                if maps is not None:
                    maps.tick(world, t)
                print(f"tick {trial} {t}", flush=True)

            started = time.perf_counter()
            result = run_world(world, transport, config.horizon, policy.max_rounds, on_tick=on_tick,
                               welfare=setup.step_welfare(config, world), comm=config.comm_schedule())
            result.wall_time = time.perf_counter() - started
            if transport.clamped:
                transport._note(f"{transport.clamped} planning time(s) above what the world measured, "
                                f"bounded by it in trial {trial}")
            msg = wire.ResultsMsg.of(trial, result)
            # the results are the trial's record: a recorder restarting now should hear them (for a
            # while: one that never comes back must not keep them from being published)
            try:
                wait_for_roles(node, set(wait_for), round_timeout, stop)
            except TimeoutError as e:
                transport._note(f"{str(e).removeprefix('world: ')}: trial {trial}'s results published all the same")
            if maps is not None:
                maps.flush()  # the trial's maps before its results
            node.publish(node.keys.results, msg)
            print(msg.model_dump_json(), flush=True)
        return 0
    except Stopped:
        print("world: stopped", file=sys.stderr)
        return 130
    except TimeoutError as e:
        print(e, file=sys.stderr)
        return 1
    finally:
        if maps is not None:
            maps.close()
        if node is not None:
            node.close()
