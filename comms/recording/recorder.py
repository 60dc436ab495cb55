"""``mrta record``: every message of a run into one MCAP file.

One channel per key expression, each with the JSON schema of its pydantic model (encoding
``jsonschema``, messages ``json``); log time is when the recorder received the message, publish
time the router's timestamp. The subscriber callback only queues; one writer thread owns the
``mcap`` writer (it is not thread-safe). Small chunks keep what a crash loses small; SIGINT/SIGTERM
drain the queue and finish the file (summary and footer), once nothing arrived for :data:`SETTLE_S`
(a run stopped before its end stops the other roles first: what they sent last may still be on its
way), or for :data:`SETTLE_DONE_S` once the file holds the results of every trial of the run
(:class:`Complete`; a run that is over stops the recorder first). Messages that fail validation
are still recorded, raw, on their key with the encoding ``application/octet-stream``: the record
hides nothing, but keeps only the first :data:`RAW_KEEP` bytes of such a payload (how many were cut
is counted).

The queue between the callback and the writer is bounded in bytes (:data:`QUEUE_BYTES`): when the
writer falls that far behind, the callback waits, which slows what the router delivers (blocking
congestion control) rather than dropping a message or growing without end; the times it waited are
counted. The counts are the file's last metadata record (``mrta.recorder``), each metadata record
carries its digest (:mod:`comms.recording.metadata`).
"""

from __future__ import annotations

import collections
import gc
import json
import sys
import threading
import time
from pathlib import Path

import zenoh
from mcap.writer import CompressionType, Writer

from comms.bus import wire
from comms.bus.acl import RECORDER
from comms.bus.node import Node
from comms.recording.metadata import signed

CHUNK_SIZE = 64 * 1024
RAW = wire.RAW
RAW_KEEP = 4096
QUEUE_BYTES = 32 << 20
SETTLE_S = 0.3  # quiet time before a stopped recorder closes its subscription (at most SETTLE_MAX_S)
SETTLE_DONE_S = 0.05  # ... once it holds every trial's results
SETTLE_MAX_S = 3.0


class McapSink:
    """Single-threaded MCAP writing: schemas and channels registered on first use."""

    def __init__(self, path: Path, metadata: dict[str, str]) -> None:
        self._file = open(path, "wb")
        self._writer = Writer(self._file, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="mrta")
        self.metadata("mrta.run", metadata)
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[str, str], int] = {}
        self.written = 0

    def metadata(self, name: str, data: dict[str, str]) -> None:
        self._writer.add_metadata(name, signed(data))

    def _channel(self, key: str, schema: str) -> int:
        channel = self._channels.get((key, schema))
        if channel is None:
            schema_id: int | None
            if schema == RAW:
                schema_id, encoding = 0, RAW
            else:
                schema_id = self._schemas.get(schema)
                if schema_id is None:
                    data = json.dumps(wire.MODELS[schema].model_json_schema() | {"title": schema}).encode()
                    schema_id = self._schemas[schema] = self._writer.register_schema(schema, "jsonschema", data)
                encoding = "json"
            channel = self._channels[(key, schema)] = self._writer.register_channel(
                key, encoding, schema_id, metadata={"schema": schema})
        return channel

    def write(self, key: str, schema: str, payload: bytes, log_ns: int, publish_ns: int) -> None:
        self._writer.add_message(self._channel(key, schema), log_time=log_ns, data=payload,
                                 publish_time=publish_ns, sequence=self.written)
        self.written += 1

    def finish(self) -> None:
        self._writer.finish()
        self._file.close()


class BoundedQueue:
    """A FIFO holding at most ``limit`` bytes of payload (one item more if a single one is larger):
    ``put`` waits while it is full."""

    def __init__(self, limit: int) -> None:
        self._items: collections.deque = collections.deque()
        self._bytes = 0
        self._limit = limit
        self._cv = threading.Condition()
        self.waits = 0

    def put(self, item, size: int) -> None:
        with self._cv:
            if self._items and self._bytes + size > self._limit:
                self.waits += 1
                while self._items and self._bytes + size > self._limit:
                    self._cv.wait()
            self._items.append((item, size))
            self._bytes += size
            self._cv.notify_all()

    def get(self):
        with self._cv:
            while not self._items:
                self._cv.wait()
            item, size = self._items.popleft()
            self._bytes -= size
            self._cv.notify_all()
            return item


class Complete:
    """Whether the recording holds the results of every trial its run info announces. The results are
    the world's last word, and the router passed on to the recorder whatever the world waited for
    before it could publish them; what may still come is what no one waited for at the last tick (a
    status of a hub that could not plan), which left its hub before the world's last commit."""

    def __init__(self) -> None:
        self._trials: int | None = None
        self._results: set[int] = set()
        self.done = threading.Event()

    def saw(self, msg: wire.Wire) -> None:
        if isinstance(msg, wire.RunInfo):
            self._trials = json.loads(msg.config)["trials"]
        elif isinstance(msg, wire.ResultsMsg):
            self._results.add(msg.trial)
        else:
            return
        if self._trials is not None and self._results >= set(range(self._trials)):
            self.done.set()


def _publish_ns(sample: zenoh.Sample, fallback: int) -> int:
    ts = sample.timestamp
    return ts.get_time_as_ntp64().as_nanos() if ts is not None else fallback


def main(conf, run: str, out: Path, stop, router_config: Path | None = None,
         segment: dict[str, str] | None = None, spare: int | None = None) -> int:
    """``segment``: for a recorder started again, its index, the previous segment and the gap."""
    node = Node(conf, wire.Keys(run), RECORDER, spare=spare, stop=stop)
    out.parent.mkdir(parents=True, exist_ok=True)
    sink = McapSink(out, {"run": run})
    if router_config is not None:
        sink.metadata("mrta.router", {"config": router_config.read_text()})
    if segment:
        sink.metadata("mrta.segment", segment)
    pending = BoundedQueue(QUEUE_BYTES)
    cut = {"raw": 0, "raw_bytes_cut": 0}
    complete = Complete()

    heard = [time.monotonic()]  # when the last message arrived

    def receive(sample: zenoh.Sample) -> None:
        heard[0] = time.monotonic()
        now = time.time_ns()
        payload = sample.payload.to_bytes()
        if len(payload) > wire.MAX_PAYLOAD:  # rejected unread: keep its head only, before it is queued
            cut["raw_bytes_cut"] += len(payload) - RAW_KEEP
            payload = payload[:RAW_KEEP]
            encoding = RAW
        else:
            encoding = str(sample.encoding)
        pending.put((str(sample.key_expr), encoding, payload, now, _publish_ns(sample, now)), len(payload))

    def writer() -> None:
        while True:
            item = pending.get()
            if item is None:
                return
            key, encoding, payload, log_ns, publish_ns = item
            try:
                complete.saw(wire.decode(key, encoding, payload))
                schema = encoding.partition(";")[2]
            except wire.Rejected:
                schema = RAW
                cut["raw"] += 1
                if len(payload) > RAW_KEEP:
                    cut["raw_bytes_cut"] += len(payload) - RAW_KEEP
                    payload = payload[:RAW_KEEP]
            sink.write(key, schema, payload, log_ns, publish_ns)

    thread = threading.Thread(target=writer, name="mcap-writer")
    thread.start()
    try:
        subscriber = node.session.declare_subscriber(node.keys.all, receive)
        gc.freeze()  # as a hub does once it is set up (comms.bus.hub_node.main)
        node.announce()
        print(f"recorder: writing {out}", flush=True)
        while not stop.wait(0.2):
            pass
        stopped = time.monotonic()
        while (time.monotonic() - heard[0] < (SETTLE_DONE_S if complete.done.is_set() else SETTLE_S)
               and time.monotonic() - stopped < SETTLE_MAX_S):
            time.sleep(0.01)
        subscriber.undeclare()
        return 0
    finally:
        pending.put(None, 0)
        thread.join()
        sink.metadata("mrta.recorder", {"rejected_payloads": str(cut["raw"]),
                                        "raw_bytes_cut": str(cut["raw_bytes_cut"]),
                                        "queue_waits": str(pending.waits)})
        sink.finish()
        print(f"recorder: {sink.written} messages in {out}", file=sys.stderr, flush=True)
        node.close()
