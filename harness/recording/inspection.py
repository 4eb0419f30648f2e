"""``swarm info`` and ``swarm doctor``: what is in a recording, and whether it is sound.

``doctor`` walks the file's records itself (the mcap library checks only chunk CRCs, and only
when asked) and checks, as the official ``mcap doctor`` does:

- structure: the magic at both ends, every record whole, a data end, a summary and a footer;
- CRCs: each chunk's uncompressed data, each attachment, the data section and the summary;
- indexes: every chunk index points to its chunk with its time range, every message index entry
  to a message of its channel and time, and the statistics count what is there;
- schemas: every channel has its schema; JSON payloads parse and carry their schema's required
  fields with the right JSON types; MAVLink payloads are whole frames with good checksums;
- time: per channel, log times never go back and sequence numbers count up; a message's
  publish time and its payload's ``t_ns`` are its log time (the harness's convention).
"""

from __future__ import annotations

import io
import json
import struct
import zlib
from collections import Counter, defaultdict
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Chunk, ChunkIndex, Footer, Message, MessageIndex, Schema, Statistics
from pymavlink.dialects.v20 import common as mavlink

from contracts.messages import MAVLINK_ENCODING
from harness.recording.reader import Recording

MAGIC = b"\x89MCAP0\r\n"
RECORD_HEAD = struct.Struct("<BQ")
"""Opcode and record length: what precedes every record's body."""
SHOWN_PER_CHECK = 5
"""Findings printed per check; the rest are counted."""
DECODE_ERRORS = (
    McapError,
    struct.error,
    ValueError,
    EOFError,
    KeyError,
    IndexError,
    UnicodeDecodeError,
    zstandard.ZstdError,
)
"""What decoding a damaged record can raise."""
JSON_TYPES: dict[str, type | tuple[type, ...]] = {
    "object": dict,
    "array": list,
    "string": str,
    "boolean": bool,
    "integer": int,
    "number": (int, float),
}


# ----------------------------------------------------------------------------- info
def info(path: str | Path) -> str:
    """A readable description of a recording: duration, topics, metadata, attachments."""
    with Recording(path) as rec:
        channels = delivery(rec)
        lines = [
            f"file:        {rec.path} ({rec.path.stat().st_size:,} bytes, {rec.header.library})",
            f"duration:    {rec.duration_s:.3f} s simulated ({rec.start_ns} .. {rec.end_ns} ns)",
            f"messages:    {rec.message_count:,} on {len(rec.topics)} topics",
            f"delivery:    {_delivery_line(channels)}",
            "topics:",
        ]
        width = max((len(t) for t in rec.topics), default=0)
        prefix = rec.run_prefix() + "/"
        for topic in rec.topics.values():
            c = channels.get(topic.name.removeprefix(prefix))
            note = (
                ""
                if c is None or not c["lost"]
                else f"  LOST {c['lost']:,} of {c['sent'] or c['received'] + c['lost']:,}"
            )
            lines.append(
                f"  {topic.name:<{width}}  {topic.count:>7,}  {topic.schema_name} ({topic.message_encoding}){note}"
            )
        lines.append("metadata:")
        for name, values in rec.metadata().items():
            lines.append(f"  {name}:")
            lines += [f"    {k} = {_short(v)}" for k, v in values.items()]
        lines.append("attachments:")
        lines += [f"  {a.name}  {a.media_type}  {len(a.data):,} bytes" for a in rec.attachments().values()]
    return "\n".join(lines)


def delivery(rec: Recording) -> dict[str, dict]:
    """Per key (relative to the run prefix): what its publisher sent, what the recorder received,
    wrote and lost (the ``recorder`` metadata's ``channels``); empty for an older recording."""
    raw = rec.metadata().get("recorder", {}).get("channels")
    try:
        channels = json.loads(raw) if raw else {}
    except ValueError:
        return {}
    return channels if isinstance(channels, dict) else {}


def _delivery_line(channels: dict[str, dict]) -> str:
    if not channels:
        return "not counted (a recording without sequence numbers)"
    lost = sum(c.get("lost", 0) for c in channels.values())
    sent = sum(c.get("sent") or c.get("received", 0) for c in channels.values())
    silent = sorted(k for k, c in channels.items() if c.get("sent") is None)
    text = f"{lost:,} lost of {sent:,} sent"
    if silent:
        text += f"; no count from the publishers of {len(silent)} keys (killed?): {', '.join(silent[:4])}"
        text += " ..." if len(silent) > 4 else ""
    return text


def _short(value: str, most: int = 100) -> str:
    return value if len(value) <= most else value[: most - 3] + "..."


# ----------------------------------------------------------------------------- doctor
@dataclass
class Diagnosis:
    """What ``doctor`` found: problems by check, and counts of what it looked at."""

    problems: dict[str, list[str]] = field(default_factory=lambda: defaultdict(list))
    counts: Counter = field(default_factory=Counter)

    @property
    def ok(self) -> bool:
        return not self.problems

    def add(self, check: str, text: str) -> None:
        self.problems[check].append(text)

    def report(self) -> str:
        seen = ", ".join(f"{n:,} {what}" for what, n in sorted(self.counts.items()))
        if self.ok:
            return f"ok: {seen}"
        lines = [f"PROBLEMS ({sum(map(len, self.problems.values()))}); looked at {seen}"]
        for check, texts in self.problems.items():
            lines.append(f"  {check}: {len(texts)}")
            lines += [f"    {t}" for t in texts[:SHOWN_PER_CHECK]]
            if len(texts) > SHOWN_PER_CHECK:
                lines.append(f"    ... and {len(texts) - SHOWN_PER_CHECK} more")
        return "\n".join(lines)


@dataclass(frozen=True)
class _Record:
    opcode: int
    offset: int
    """Where the record starts (its opcode byte)."""
    body: memoryview


def doctor(path: str | Path) -> Diagnosis:
    """Check a recording completely (see the module docstring); never raises on a bad file."""
    d = Diagnosis()
    with open(path, "rb") as f:
        if f.seek(0, 2) < 2 * len(MAGIC):
            d.add("structure", f"{f.tell()} bytes: too short for an MCAP file")
            return d
        f.seek(0)
        data = f.read()
    try:
        _FileCheck(memoryview(data), d).run()
    except DECODE_ERRORS as exc:  # a record whose fields make no sense (its CRC said so, if it had one)
        d.add("structure", f"a record does not decode: {type(exc).__name__}: {exc}")
    return d


class _FileCheck:
    """One pass over the raw records of a file, then the summary against what was found."""

    def __init__(self, data: memoryview, d: Diagnosis) -> None:
        self.data = data
        self.d = d
        self.schemas: dict[int, Schema] = {}
        self._checks: dict[int, Check] = {}
        """Compiled JSON schemas by schema id."""
        self.channels: dict[int, Channel] = {}
        self.chunks: dict[int, Chunk] = {}
        """Chunks by their offset in the file."""
        self.chunk_messages: dict[int, dict[int, tuple[int, int]]] = {}
        """Per chunk offset: (channel id, log time) of the message at each offset inside it, for
        the message indexes (so no chunk is decompressed twice)."""
        self.counts: Counter = Counter()
        """Messages per channel id."""
        self.last_time: dict[int, int] = {}
        self.last_sequence: dict[int, int] = {}

    def run(self) -> None:
        if bytes(self.data[:8]) != MAGIC:
            self.d.add("structure", "the file does not start with the MCAP magic")
            return
        if bytes(self.data[-8:]) != MAGIC:
            self.d.add("structure", "the file does not end with the MCAP magic: truncated (swarm doctor --recover)")
        data_end = self._data_section()
        if data_end is None:
            self.d.add("structure", "no data end record: the writer did not finish (swarm doctor --recover)")
            return
        self._summary_section(data_end)

    # ------------------------------------------------------------------ data section
    def _records(self, start: int, stop: int) -> Iterator[_Record]:
        return walk(self.data, start, stop, lambda text: self.d.add("structure", text))

    def _data_section(self) -> int | None:
        """Check every record up to the data end; return the data end's offset."""
        for r in self._records(len(MAGIC), len(self.data) - len(MAGIC)):
            if r.opcode == Opcode.DATA_END:
                (crc,) = struct.unpack_from("<I", r.body)
                actual = zlib.crc32(self.data[: r.offset])
                if crc not in (0, actual):
                    self.d.add("crc", f"data section: recorded {crc:#010x}, computed {actual:#010x}")
                return r.offset
            try:
                self._data_record(r)
            except DECODE_ERRORS as exc:
                self.d.add("structure", f"record 0x{r.opcode:02x} at byte {r.offset} does not decode: {exc}")
        return None

    def _data_record(self, r: _Record) -> None:
        stream = ReadDataStream(io.BytesIO(r.body))
        if r.opcode == Opcode.CHUNK:
            self.d.counts["chunks"] += 1
            chunk = Chunk.read(stream)
            self.chunks[r.offset] = chunk
            self._chunk(chunk, r.offset)
        elif r.opcode == Opcode.ATTACHMENT:
            self.d.counts["attachments"] += 1
            attachment = Attachment.read(stream)
            (crc,) = struct.unpack_from("<I", r.body, len(r.body) - 4)
            actual = zlib.crc32(r.body[:-4])
            if crc not in (0, actual):
                self.d.add("crc", f"attachment {attachment.name!r}: recorded {crc:#010x}, computed {actual:#010x}")
        elif r.opcode in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE):
            self._inner(r)
        elif r.opcode == Opcode.METADATA:
            self.d.counts["metadata"] += 1

    def _chunk(self, chunk: Chunk, offset: int) -> None:
        try:
            raw = chunk.data if chunk.compression == "" else zstandard.decompress(chunk.data, chunk.uncompressed_size)
        except zstandard.ZstdError as exc:
            self.d.add("structure", f"chunk at byte {offset}: does not decompress ({exc})")
            return
        actual = zlib.crc32(raw)
        if chunk.uncompressed_crc not in (0, actual):
            self.d.add(
                "crc", f"chunk at byte {offset}: recorded {chunk.uncompressed_crc:#010x}, computed {actual:#010x}"
            )
            return
        times = []
        messages = self.chunk_messages[offset] = {}

        def cut(text: str) -> None:
            self.d.add("structure", f"chunk at byte {offset}: {text}")

        for r in walk(memoryview(raw), 0, len(raw), cut, where="offset"):
            message = self._inner(r)
            if message is not None:
                times.append(message.log_time)
                messages[r.offset] = (message.channel_id, message.log_time)
        if times and (min(times) != chunk.message_start_time or max(times) != chunk.message_end_time):
            self.d.add(
                "index",
                f"chunk at byte {offset}: says {chunk.message_start_time}..{chunk.message_end_time} "
                f"ns, holds {min(times)}..{max(times)} ns",
            )

    def _inner(self, r: _Record) -> Message | None:
        stream = ReadDataStream(io.BytesIO(r.body))
        if r.opcode == Opcode.SCHEMA:
            schema = Schema.read(stream)
            self.schemas[schema.id] = schema
            if schema.encoding == "jsonschema":
                try:
                    self._checks[schema.id] = compile_schema(json.loads(schema.data))
                except (ValueError, AttributeError, TypeError):
                    self.d.add("schema", f"schema {schema.name!r}: its JSON schema does not parse")
        elif r.opcode == Opcode.CHANNEL:
            channel = Channel.read(stream)
            self.channels[channel.id] = channel
            if channel.schema_id != 0 and channel.schema_id not in self.schemas:
                self.d.add("schema", f"channel {channel.topic!r}: schema {channel.schema_id} not defined before it")
        elif r.opcode == Opcode.MESSAGE:
            message = Message.read(stream, len(r.body))
            self._message(message)
            return message
        return None

    def _message(self, m: Message) -> None:
        self.d.counts["messages"] += 1
        self.counts[m.channel_id] += 1
        channel = self.channels.get(m.channel_id)
        if channel is None:
            self.d.add("schema", f"a message on channel {m.channel_id}, which is not defined before it")
            return
        topic = channel.topic
        if m.log_time < self.last_time.get(m.channel_id, m.log_time):
            self.d.add("time", f"{topic}: log time goes back to {m.log_time} ns after {self.last_time[m.channel_id]}")
        self.last_time[m.channel_id] = m.log_time
        previous = self.last_sequence.get(m.channel_id)
        if previous is not None and m.sequence != previous + 1:
            self.d.add("time", f"{topic}: sequence {m.sequence} follows {previous}")
        self.last_sequence[m.channel_id] = m.sequence
        if m.publish_time != m.log_time:
            self.d.add("time", f"{topic} @ {m.log_time} ns: publish time {m.publish_time} ns")
        if channel.message_encoding == MAVLINK_ENCODING:
            self._mavlink(topic, m)
        elif channel.message_encoding == "json":
            self._json(topic, m, self._checks.get(channel.schema_id))

    def _json(self, topic: str, m: Message, check: Check | None) -> None:
        try:
            payload = json.loads(m.data)
        except ValueError:
            self.d.add("schema", f"{topic} @ {m.log_time} ns: the payload is not JSON")
            return
        if check is not None:
            problems: list[str] = []
            check(payload, (), problems)
            for problem in problems:
                self.d.add("schema", f"{topic} @ {m.log_time} ns: {problem}")
        if isinstance(payload, dict) and "t_ns" in payload and payload["t_ns"] != m.log_time:
            self.d.add("time", f"{topic} @ {m.log_time} ns: payload t_ns = {payload['t_ns']}")

    def _mavlink(self, topic: str, m: Message) -> None:
        try:
            frames = decode_strict(m.data)
        except ValueError as exc:
            self.d.add("schema", f"{topic} @ {m.log_time} ns: {exc}")
            return
        self.d.counts["MAVLink frames"] += len(frames)

    # ------------------------------------------------------------------ summary section
    def _summary_section(self, data_end: int) -> None:
        footer_at = len(self.data) - len(MAGIC) - RECORD_HEAD.size - 20
        if footer_at < data_end or self.data[footer_at] != Opcode.FOOTER:
            self.d.add("structure", "no footer record before the closing magic")
            return
        footer = Footer.read(ReadDataStream(io.BytesIO(self.data[footer_at + RECORD_HEAD.size : -len(MAGIC)])))
        if footer.summary_start == 0:
            self.d.add("index", "the file has no summary section (no indexes or statistics)")
            return
        actual = zlib.crc32(self.data[footer.summary_start : len(self.data) - len(MAGIC) - 4])
        if footer.summary_crc not in (0, actual):
            self.d.add("crc", f"summary: recorded {footer.summary_crc:#010x}, computed {actual:#010x}")
        stop = footer.summary_offset_start or footer_at
        stats = None
        indexed = 0
        for r in self._records(footer.summary_start, stop):
            stream = ReadDataStream(io.BytesIO(r.body))
            try:
                if r.opcode == Opcode.CHUNK_INDEX:
                    indexed += 1
                    self._chunk_index(ChunkIndex.read(stream))
                elif r.opcode == Opcode.STATISTICS:
                    stats = Statistics.read(stream)
            except DECODE_ERRORS as exc:
                self.d.add("index", f"summary record 0x{r.opcode:02x} at byte {r.offset} does not decode: {exc}")
        if indexed != len(self.chunks):
            self.d.add("index", f"{indexed} chunk indexes for {len(self.chunks)} chunks")
        self._statistics(stats)

    def _chunk_index(self, index: ChunkIndex) -> None:
        chunk = self.chunks.get(index.chunk_start_offset)
        if chunk is None:
            self.d.add("index", f"a chunk index points to byte {index.chunk_start_offset}, where no chunk starts")
            return
        if (index.message_start_time, index.message_end_time) != (chunk.message_start_time, chunk.message_end_time):
            self.d.add("index", f"chunk index at {index.chunk_start_offset}: time range differs from its chunk's")
        messages = self.chunk_messages.get(index.chunk_start_offset, {})  # empty if it did not decompress
        for channel_id, at in index.message_index_offsets.items():
            head_at = at + RECORD_HEAD.size
            opcode, length = RECORD_HEAD.unpack_from(self.data, at)
            if opcode != Opcode.MESSAGE_INDEX:
                self.d.add("index", f"message index of channel {channel_id} at byte {at}: no such record")
                continue
            entries = MessageIndex.read(ReadDataStream(io.BytesIO(self.data[head_at : head_at + length])))
            for log_time, offset in entries.records:
                self.d.counts["index entries"] += 1
                if messages.get(offset) != (channel_id, log_time):
                    self.d.add(
                        "index",
                        f"channel {channel_id} @ {log_time} ns: the index entry points to offset "
                        f"{offset} of chunk {index.chunk_start_offset}, which holds no such message",
                    )

    def _statistics(self, stats: Statistics | None) -> None:
        if stats is None:
            self.d.add("index", "no statistics record")
            return
        found = sum(self.counts.values())
        if stats.message_count != found:
            self.d.add("index", f"statistics count {stats.message_count} messages, the file holds {found}")
        for channel_id, n in stats.channel_message_counts.items():
            if n != self.counts.get(channel_id, 0):
                topic = self.channels[channel_id].topic if channel_id in self.channels else channel_id
                self.d.add(
                    "index", f"statistics count {n} messages on {topic}, the file holds {self.counts[channel_id]}"
                )


def walk(data: memoryview, start: int, stop: int, cut: Callable[[str], None], where: str = "byte") -> Iterator[_Record]:
    """The records in ``data[start:stop]``; ``cut(text)`` hears where one is cut short."""
    at = start
    while at < stop:
        if at + RECORD_HEAD.size > stop:
            cut(f"a record header is cut at {where} {at}")
            return
        opcode, length = RECORD_HEAD.unpack_from(data, at)
        body_at = at + RECORD_HEAD.size
        if body_at + length > stop:
            cut(f"record 0x{opcode:02x} at {where} {at} is cut ({length} bytes announced)")
            return
        yield _Record(opcode, at, data[body_at : body_at + length])
        at = body_at + length


Check = Callable[[object, tuple, list], None]
"""A compiled schema: ``check(value, where, problems)`` appends what is wrong with ``value``
(``where``: the path as a tuple of names and indices, formatted only for a problem)."""


def json_problems(value: object, schema: dict) -> list[str]:
    """Where ``value`` breaks ``schema``'s types and required properties (the JSON-schema subset
    the harness's and Foxglove's schemas use: type, properties, required, items, min/maxItems)."""
    problems: list[str] = []
    compile_schema(schema)(value, (), problems)
    return problems


def _path(where: tuple) -> str:
    text = "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in where).lstrip(".")
    return text or "payload"


def compile_schema(schema: dict) -> Check:
    """``schema`` as a function, compiled once per schema (doctor checks every message)."""
    kind = schema.get("type")
    expected = JSON_TYPES.get(kind) if isinstance(kind, str) else None
    numeric = kind in ("integer", "number")
    required = tuple(schema.get("required", ()))
    properties = {name: compile_schema(sub) for name, sub in schema.get("properties", {}).items()}
    items = compile_schema(schema["items"]) if "items" in schema else None
    least, most = schema.get("minItems", 0), schema.get("maxItems")

    def check(value: object, where: tuple, problems: list) -> None:
        if expected is not None and (not isinstance(value, expected) or (numeric and isinstance(value, bool))):
            problems.append(f"{_path(where)}: {type(value).__name__} where the schema has {kind}")
            return
        if type(value) is dict:
            problems += [f"{_path(where)}: no {name!r}" for name in required if name not in value]
            for name, sub in properties.items():
                if name in value:
                    sub(value[name], (*where, name), problems)
        elif type(value) is list:
            if len(value) < least or (most is not None and len(value) > most):
                problems.append(f"{_path(where)}: {len(value)} items")
            if items is not None:
                for i, item in enumerate(value):
                    items(item, (*where, i), problems)

    return check


def decode_strict(data: bytes) -> list[mavlink.MAVLink_message]:
    """The MAVLink 2 frames of one datagram; ``ValueError`` on a bad checksum, an unknown
    message, a truncated frame or bytes between frames."""
    mav = mavlink.MAVLink(None)
    try:
        frames = mav.parse_buffer(data) or []
    except mavlink.MAVError as exc:
        raise ValueError(f"bad MAVLink frame: {exc}") from None
    if mav.buf_len():
        raise ValueError(f"{mav.buf_len()} bytes after the last whole MAVLink frame")
    return frames
