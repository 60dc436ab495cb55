"""Reading a run's MCAP recording back, also when the recorder never finished it.

A finished file is read through its index. A file without a footer (a recorder killed with SIGKILL,
a disk that filled up, a copy cut short) is read as a stream up to the first damaged record: every
complete message before it is recovered, and how many records could not be read is reported (the
rest of a damaged chunk, or the bytes after it).

What a recording says is read through the same checks the roles apply: a message that does not
validate, or travels on a key that does not carry its kind (:meth:`comms.bus.wire.Keys.misplaced`),
is never taken for what it claims (:meth:`Recording.of` leaves it out; :meth:`Recording.misplaced`
names it). The recorder signs each metadata record with its digest (:mod:`comms.recording.metadata`),
so that a flipped bit in it is
reported as damage and the record left out, never taken for what the run said.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TypeVar

from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from pydantic import ValidationError

from agents.registry import load_config
from comms.bus import wire
from comms.recording.metadata import intact
from world.config import ConfigError, SimulationConfig

W = TypeVar("W", bound=wire.Wire)


@dataclass(frozen=True)
class Recorded:
    topic: str
    schema: str  # model name, or application/octet-stream for what failed validation
    log_time: int
    publish_time: int
    data: bytes

    def decode(self) -> wire.Wire | None:
        """The message, or None if it does not validate (or was recorded raw)."""
        model = wire.MODELS.get(self.schema)
        if model is None:
            return None
        try:
            return model.model_validate_json(self.data)
        except ValidationError:
            return None


@dataclass
class Recording:
    path: Path
    messages: list[Recorded]
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    complete: bool = True  # the file had its summary and footer
    unreadable: int = 0  # records (or whole chunks) that could not be recovered
    problem: str = ""

    def of(self, model: type[W]) -> list[tuple[Recorded, W]]:
        """Every recorded message of one kind that validates, on a key of this run that carries it, in
        recording order."""
        name = wire.schema_name_of(model)
        keys = self.keys()
        found = []
        for m in self.messages:
            if m.schema == name and isinstance(msg := m.decode(), model) and keys is not None \
                    and keys.misplaced(m.topic, msg) is None:
                found.append((m, msg))
        return found

    def misplaced(self) -> list[tuple[Recorded, str]]:
        """Every message that validates but travels on a key that does not carry it, and why."""
        keys = self.keys()
        out = []
        for m in self.messages:
            msg = m.decode()
            if msg is not None and keys is not None and (why := keys.misplaced(m.topic, msg)):
                out.append((m, why))
        return out

    def info(self) -> wire.RunInfo | None:
        """The run's description: the first RunInfo on its own run's info key."""
        for m in self.messages:
            if m.schema == "RunInfo" and isinstance(msg := m.decode(), wire.RunInfo):
                try:
                    if wire.Keys(msg.run).info == m.topic:
                        return msg
                except ValueError:  # a run id that is no key chunk
                    continue
        return None

    def keys(self) -> wire.Keys | None:
        """The run's keys: its RunInfo's, or in a later segment (which has none) the recorder's word."""
        info = self.info()
        if info is not None:
            return wire.Keys(info.run)
        try:
            return wire.Keys(self.metadata.get("mrta.run", {}).get("run", ""))
        except ValueError:
            return None

    def config(self) -> SimulationConfig:
        """The recorded configuration (ConfigError, one line, if there is none or it cannot run)."""
        info = self.info()
        if info is None:
            raise ConfigError(f"{self.path}: no RunInfo message: the recording does not say its configuration")
        try:
            settings = json.loads(info.config)
        except json.JSONDecodeError:
            settings = None
        if not isinstance(settings, dict):
            raise ConfigError(f"{self.path}: the recorded configuration is not a JSON object")
        try:
            return load_config(**settings)
        except ConfigError as e:
            raise ConfigError(f"{self.path}: the recorded configuration cannot run: {e}") from None


def read(path: str | Path) -> Recording:
    path = Path(path)
    try:
        with open(path, "rb") as f:
            reader = make_reader(f)
            messages = [Recorded(c.topic, c.metadata.get("schema", s.name if s else wire.RAW), m.log_time,
                                 m.publish_time, m.data) for s, c, m in reader.iter_messages(log_time_order=False)]
            metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        rec = Recording(path, messages, metadata)
    except Exception:  # any damage (the mcap reader raises many kinds): read it as a stream instead
        rec = _recover(path)
    return _checked_metadata(rec)


def _checked_metadata(rec: Recording) -> Recording:
    """Leave out every metadata record whose digest does not match (and say so)."""
    damaged = [name for name, data in rec.metadata.items() if not intact(data)]
    for name in damaged:
        del rec.metadata[name]
    if damaged:
        note = f"metadata damaged (digest mismatch): {', '.join(sorted(n[:40] for n in damaged))}"
        rec.problem = f"{rec.problem}; {note}" if rec.problem else note
    return rec


def _recover(path: Path) -> Recording:
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    messages: list[Recorded] = []
    metadata: dict[str, dict[str, str]] = {}
    unreadable = 0
    problem = ""

    def take(record) -> None:
        nonlocal unreadable
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            channels[record.id] = record
        elif isinstance(record, Message):
            ch = channels.get(record.channel_id)
            if ch is None:
                unreadable += 1
                return
            messages.append(Recorded(ch.topic, ch.metadata.get("schema", wire.RAW), record.log_time,
                                     record.publish_time, record.data))
        elif isinstance(record, Metadata):
            metadata[record.name] = dict(record.metadata)
        elif isinstance(record, Chunk):
            try:
                for inner in breakup_chunk(record, validate_crc=True):
                    take(inner)
            except Exception as e:  # a damaged chunk: nothing in it can be trusted
                unreadable += 1
                raise _Damaged(str(e)) from None

    with open(path, "rb") as f:
        try:
            for record in StreamReader(f, skip_magic=False, emit_chunks=True).records:
                take(record)
        except _Damaged as e:
            problem = f"damaged chunk: {e}"
        except Exception as e:  # the stream ends or breaks: keep what came before
            problem = f"file ends or breaks after {len(messages)} messages: {type(e).__name__}"
            unreadable += 1
    return Recording(path, messages, metadata, complete=False, unreadable=unreadable,
                     problem=problem or "no summary or footer")


class _Damaged(Exception):
    pass
