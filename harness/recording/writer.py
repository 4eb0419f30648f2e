"""MCAP recordings: one self-contained file per run, and recovery of a truncated one.

``McapWriter`` writes zstd-compressed chunks with message and chunk indexes and every CRC MCAP has
(chunks, attachments, the data section, the summary), registers one schema
per channel, and stamps every message with simulated time (log time and publish time). JSON
payloads are serialized canonically (sorted keys, no spaces), so the same messages give the same
bytes. ``recover`` rewrites every message that a streaming reader can still decode from a file
whose writer was killed before ``finish`` (the ordinary reader refuses such a file).

The summary at the end of a file indexes every chunk, so a writer keeps each chunk's index until
it finishes. The ``mcap`` library keeps a dict of offsets per channel in each (about 26 KiB a
chunk at 300 channels: 8 MiB a simulated minute for a recorder that ends a chunk every half
second); packed as the file holds them (10 bytes a channel) they were still 2-3 MiB a simulated
minute at 100 vehicles (800 channels, 15 chunks a simulated second). ``McapWriter`` writes each
index, once its chunk is written, to an unnamed spill file beside it (``SpilledIndex``) and keeps
where it is: about 60 bytes a chunk, so a long run's recorder does not grow with it
(docs/benchmarks.md, the soak).
"""

from __future__ import annotations

import io
import json
import struct
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

import zstandard
from mcap.data_stream import RecordBuilder
from mcap.exceptions import McapError
from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from contracts.errors import HarnessError
from contracts.messages import LIBRARY, PROFILE, canonical_json

TRUNCATION_ERRORS = (McapError, EOFError, ValueError, OSError, struct.error, zstandard.ZstdError)
"""What the streaming reader raises where a file stops mid-record or mid-chunk."""
CHUNK_BYTES = 256 * 1024
"""Chunk size: what a killed recorder can lose at most (the open chunk), unless it ``flush``es
sooner (the recorder does, every half second of simulated time)."""


class SpilledIndex:
    """A chunk index the writer has written to its spill file (the record's bytes, as the summary
    will hold them): what stays in memory is where they are. The library's ``finish`` asks each
    index of its list to ``write`` itself into the summary, and this one copies its bytes back."""

    __slots__ = ("_spill", "_offset", "_length")

    def __init__(self, spill: BinaryIO, record: bytes) -> None:
        self._spill = spill
        self._offset = spill.seek(0, io.SEEK_END)
        self._length = spill.write(record)

    def write(self, stream: RecordBuilder) -> None:
        self._spill.seek(self._offset)
        stream.write(self._spill.read(self._length))


class McapWriter:
    """Writes one MCAP file. Use as a context manager; ``close`` is safe to call twice.

    Args:
        path: the file to create (replaced if it exists).
        chunk_size: bytes per chunk before it is compressed and written.
    """

    def __init__(self, path: str | Path, chunk_size: int = CHUNK_BYTES) -> None:
        self.path = Path(path)
        self._file = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self._writer = Writer(
            self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD, enable_data_crcs=True
        )
        self._writer.start(profile=PROFILE, library=LIBRARY)
        self._channels: dict[str, int] = {}
        self._sequence: dict[int, int] = {}
        self._closed = False
        self._chunk_indexes: list = getattr(self._writer, "_Writer__chunk_indices", [])
        """The library's chunk indexes so far (a private list: another mcap version may lack it,
        and then nothing is spilled); those before ``_spilled`` are ``SpilledIndex``es."""
        self._spilled = 0
        self._spill = tempfile.TemporaryFile(dir=self.path.parent)  # noqa: SIM115 - closed in close()

    def __enter__(self) -> McapWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def channel(self, topic: str, schema_name: str, schema: dict | None, message_encoding: str = "json") -> int:
        """Register ``topic`` once (later calls return the same id). ``schema`` is a JSON schema
        for JSON channels; for other encodings pass None and describe the bytes in ``schema_name``."""
        if topic in self._channels:
            return self._channels[topic]
        encoding = "jsonschema" if schema is not None else ""
        data = canonical_json(schema) if schema is not None else b""
        schema_id = self._writer.register_schema(schema_name, encoding, data)
        channel_id = self._writer.register_channel(topic, message_encoding, schema_id)
        self._channels[topic] = channel_id
        self._sequence[channel_id] = 0
        return channel_id

    def write(self, topic: str, time_ns: int, data: bytes) -> None:
        """A message on a registered ``topic`` at simulated time ``time_ns``."""
        channel_id = self._channels.get(topic)
        if channel_id is None:
            raise HarnessError(f"topic {topic!r} was not registered")
        seq = self._sequence[channel_id]
        self._sequence[channel_id] = seq + 1
        self._writer.add_message(channel_id, log_time=time_ns, data=data, publish_time=time_ns, sequence=seq)
        if len(self._chunk_indexes) > self._spilled:  # a chunk was full and written
            self._spill_indexes()

    def write_json(self, topic: str, time_ns: int, obj: Any) -> None:
        self.write(topic, time_ns, canonical_json(obj))

    def metadata(self, name: str, values: dict[str, str]) -> None:
        self._writer.add_metadata(name, {k: str(v) for k, v in values.items()})

    def attach(self, name: str, media_type: str, data: bytes, time_ns: int = 0) -> None:
        self._writer.add_attachment(create_time=time_ns, log_time=time_ns, name=name, media_type=media_type, data=data)

    def flush(self) -> None:
        """End the open chunk and hand everything written to the kernel (no fsync): a SIGKILL
        after this loses none of it."""
        self._writer.flush()
        self._spill_indexes()

    def _spill_indexes(self) -> None:
        """Move the chunk indexes written since the last call to the spill file."""
        record = RecordBuilder()
        for k in range(self._spilled, len(self._chunk_indexes)):
            self._chunk_indexes[k].write(record)
            self._chunk_indexes[k] = SpilledIndex(self._spill, record.end())
        self._spilled = len(self._chunk_indexes)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.finish()
        finally:
            self._file.close()
            self._spill.close()


@dataclass(frozen=True)
class RecoveryReport:
    messages: int
    channels: int
    metadata: int
    attachments: int
    complete: bool
    """True when the source reached its footer (nothing was lost)."""


def read_records(path: str | Path) -> Iterator[Schema | Channel | Message | Metadata | Attachment]:
    """Every schema, channel, message, metadata and attachment record a streaming reader can
    decode, in file order, stopping quietly where a truncated file ends."""
    with open(path, "rb") as f:
        records = StreamReader(f, record_size_limit=1 << 30).records
        while True:
            try:
                record = next(records)
            except StopIteration:
                return
            except TRUNCATION_ERRORS:
                return  # the end of what a killed writer managed to write
            if isinstance(record, Schema | Channel | Message | Metadata | Attachment):
                yield record


def recover(source: str | Path, target: str | Path) -> RecoveryReport:
    """Rewrite what is readable in ``source`` into a valid, indexed ``target``."""
    schemas: dict[int, Schema] = {}
    topics: dict[int, tuple[Channel, Schema | None]] = {}
    counts = {"messages": 0, "metadata": 0, "attachments": 0}
    complete = _has_footer(source)
    with McapWriter(target) as out:
        for r in read_records(source):
            if isinstance(r, Schema):
                schemas[r.id] = r
            elif isinstance(r, Channel):
                topics[r.id] = (r, schemas.get(r.schema_id))
            elif isinstance(r, Message) and r.channel_id in topics:
                channel, schema = topics[r.channel_id]
                _register_like(out, channel, schema)
                out.write(channel.topic, r.log_time, r.data)
                counts["messages"] += 1
            elif isinstance(r, Metadata):
                out.metadata(r.name, dict(r.metadata))
                counts["metadata"] += 1
            elif isinstance(r, Attachment):
                out.attach(r.name, r.media_type, r.data, r.log_time)
                counts["attachments"] += 1
    return RecoveryReport(channels=len(topics), complete=complete, **counts)


def _register_like(out: McapWriter, channel: Channel, schema: Schema | None) -> None:
    if schema is not None and schema.encoding == "jsonschema":
        out.channel(channel.topic, schema.name, json.loads(schema.data), channel.message_encoding)
    else:
        out.channel(channel.topic, schema.name if schema else "", None, channel.message_encoding)


def _has_footer(path: str | Path) -> bool:
    with open(path, "rb") as f:
        f.seek(0, 2)
        size = f.tell()
        if size < 8:
            return False
        f.seek(size - 8)
        return f.read(8) == b"\x89MCAP0\r\n"
