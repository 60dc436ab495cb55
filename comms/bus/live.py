"""The watcher role: ``mrta run``'s own view of the run on the bus, and its live map (``--live``).

The watcher is a session in ``mrta run``'s process with its own credentials, attached to site 1's
router over that router's local Unix socket (it needs no port, and it reaches a router that runs in
another network namespace of this machine). The router lets it hear the trials' starts, commits and
results and the map topics, nothing a hub says; it watches every role's liveliness token and those of
the spares waiting to take a role. From these the deployment knows when a role (or a spare) is up,
how far the world is (each tick's commit) and what the world found (each trial's results), without
reading any child's output.

The live view forwards every GeoJSON message to a foxglove-sdk channel of the same name on a local
Foxglove WebSocket server. The hubs' layer is published once by the world; it is sent again with
every 20th map so that a Foxglove client that connects late still sees the hubs.
"""

from __future__ import annotations

import queue
import threading
from collections import Counter

import zenoh

from comms.bus import wire
from comms.bus.acl import WATCHER
from comms.bus.node import Node

REPEAT_HUBS = 20


class Watcher:
    """The watcher's session: ``heard`` gets every commit and result in arrival order; ``appeared``
    counts the liveliness tokens of each name under ``P/alive/`` (a role started again counts once
    more)."""

    def __init__(self, conf: dict, keys: wire.Keys) -> None:
        self.node = Node(conf, keys, WATCHER)
        self.heard: queue.Queue[wire.Wire] = queue.Queue()
        self.live: LiveView | None = None
        self._appeared: Counter[str] = Counter()
        self._keys = keys
        self._lock = threading.Lock()
        for key in (keys.commit, keys.results):
            self.node.subscribe(key, lambda _, msg: self.heard.put(msg))
        self._tokens = self.node.session.liveliness().declare_subscriber(keys.alive_any, self._on_token, history=True)
        self.node.announce()

    def _on_token(self, sample: zenoh.Sample) -> None:
        name = self._keys.alive_name(str(sample.key_expr))
        if sample.kind == zenoh.SampleKind.PUT and name is not None:
            with self._lock:
                self._appeared[name] += 1

    def appeared(self, name: str) -> int:
        with self._lock:
            return self._appeared[name]

    def router(self) -> zenoh.ZenohId | None:
        """The router this session is attached to (none while it reconnects)."""
        return next(iter(self.node.session.info.routers_zid()), None)

    def serve_map(self, port: int) -> LiveView:
        self.live = LiveView(self.node, port)
        return self.live

    def close(self) -> None:
        if self.live is not None:
            self.live.close()
        self._tokens.undeclare()
        self.node.close()


class MapBridge:
    def __init__(self, keys: wire.Keys) -> None:
        # only a live view needs foxglove, not every mrta run
        from foxglove.channels import GeoJsonChannel

        self.keys = keys
        self.hubs = GeoJsonChannel("/map/hubs")
        self.map = GeoJsonChannel("/map/run")
        self._hubs_doc: str | None = None
        self.forwarded = 0

    def handle(self, key: str, msg: wire.Wire) -> None:
        from foxglove.messages import GeoJson

        if not isinstance(msg, wire.GeoJSON):
            return
        if key == self.keys.viz_hubs:
            self._hubs_doc = msg.geojson
            self.hubs.log(GeoJson(geojson=msg.geojson))
        elif key == self.keys.viz_map:
            self.map.log(GeoJson(geojson=msg.geojson))
            if self._hubs_doc is not None and self.forwarded % REPEAT_HUBS == 0:
                self.hubs.log(GeoJson(geojson=self._hubs_doc))
        self.forwarded += 1


class LiveView:
    """A Foxglove WebSocket server fed from the run's map topics, as the watcher hears them."""

    def __init__(self, node: Node, port: int) -> None:
        import foxglove

        self.server = foxglove.start_server(name="mrta", host="127.0.0.1", port=port)
        self.bridge = MapBridge(node.keys)
        node.subscribe(node.keys.viz_all, self.bridge.handle)

    @property
    def port(self) -> int:
        return self.server.port

    def close(self) -> None:
        self.server.stop()
