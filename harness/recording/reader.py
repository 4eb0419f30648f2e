"""Reading a finished recording: its topics, metadata, attachments and messages, through its index.

``Recording`` is what every recording tool starts from (``swarm info``, ``diff``, ``rerun``,
``replay``, ``plot``, ``export``). It needs the file's summary section; a file without one (a
killed recorder) is refused with a pointer to ``swarm doctor --recover``.
"""

from __future__ import annotations

import dataclasses
import functools
import json
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

from mcap.exceptions import McapError
from mcap.reader import McapReader, make_reader
from mcap.records import Attachment

from agents.scenario import Scenario, parse_scenario
from contracts.errors import HarnessError
from harness.recording.run_facts import METADATA_NAME, RunFacts, RunFactsError

END_MAGIC = b"\x89MCAP0\r\n"


class RecordingError(HarnessError):
    """A file that is not a readable, finished recording."""


@dataclass(frozen=True)
class Topic:
    """One channel of a recording."""

    name: str
    schema_name: str
    schema_encoding: str
    """``jsonschema``, or "" for raw MAVLink frames."""
    message_encoding: str
    """``json``, or ``mavlink2`` (contracts.messages.MAVLINK_ENCODING) for raw link datagrams."""
    count: int


@dataclass(frozen=True)
class Message:
    topic: str
    log_time_ns: int
    data: bytes

    def json(self) -> Any:
        return json.loads(self.data)


class Recording:
    """A recording opened for reading. Use as a context manager.

    Args:
        path: an MCAP file with a summary section (as the recorder and ``recover`` write them).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        try:
            self._file: BinaryIO = open(self.path, "rb")  # noqa: SIM115 - closed in close()
        except OSError as exc:
            raise RecordingError(f"{path}: {exc.strerror}") from None
        if not _ends_like_mcap(self._file):
            self._file.close()
            raise RecordingError(
                f"{path}: the file does not end like an MCAP file (a killed recorder?); "
                f"rebuild it with: swarm doctor {path} --recover FIXED.mcap"
            )
        self._file.seek(0)
        try:
            self._reader: McapReader = make_reader(self._file)
            summary = self._reader.get_summary()
            self.header = self._reader.get_header()
        except (McapError, EOFError, ValueError) as exc:
            self._file.close()
            raise RecordingError(f"{path}: not a readable MCAP file ({exc})") from None
        if summary is None or summary.statistics is None:
            self._file.close()
            raise RecordingError(
                f"{path}: no summary section (the recorder was killed?); "
                f"rebuild it with: swarm doctor {path} --recover FIXED.mcap"
            )
        self._summary = summary
        stats = summary.statistics
        self.topics: dict[str, Topic] = {}
        for cid, channel in sorted(summary.channels.items()):
            schema = summary.schemas.get(channel.schema_id)
            self.topics[channel.topic] = Topic(
                channel.topic,
                schema.name if schema else "",
                schema.encoding if schema else "",
                channel.message_encoding,
                stats.channel_message_counts.get(cid, 0),
            )
        self.message_count: int = stats.message_count
        self.start_ns: int = stats.message_start_time
        self.end_ns: int = stats.message_end_time

    def __enter__(self) -> Recording:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._file.close()

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) / 1e9 if self.message_count else 0.0

    def metadata(self) -> dict[str, dict[str, str]]:
        """Metadata records by name (a later record of the same name wins)."""
        return {m.name: dict(m.metadata) for m in self._reader.iter_metadata()}

    def attachments(self) -> dict[str, Attachment]:
        return {a.name: a for a in self._reader.iter_attachments()}

    def schema(self, topic: str) -> dict | None:
        """The JSON schema of a JSON topic, None for other encodings."""
        for channel in self._summary.channels.values():
            if channel.topic == topic:
                schema = self._summary.schemas.get(channel.schema_id)
                if schema is not None and schema.encoding == "jsonschema":
                    return json.loads(schema.data)
        return None

    def messages(
        self, topics: Iterable[str] | None = None, start_ns: int | None = None, time_order: bool = False
    ) -> Iterator[Message]:
        """Messages in file order (the recorder writes in log-time order, and sorts equal times
        by topic; the rare late message comes where it was written), or with ``time_order`` in
        log-time order; optionally of some topics only and from ``start_ns`` on."""
        wanted = None if topics is None else list(topics)
        if wanted == []:
            return
        for _, channel, m in self._reader.iter_messages(topics=wanted, start_time=start_ns, log_time_order=time_order):
            yield Message(channel.topic, m.log_time, m.data)

    def run_prefix(self) -> str:
        """``swarm/<run>`` of the recorded run (from its metadata, else from its topics)."""
        run_id = self.metadata().get("run", {}).get("run_id")
        if run_id:
            return f"swarm/{run_id}"
        for name in self.topics:
            parts = name.split("/")
            if len(parts) > 2 and parts[0] == "swarm":
                return "/".join(parts[:2])
        raise RecordingError(f"{self.path}: no swarm/<run>/ topics")


def _ends_like_mcap(f: BinaryIO) -> bool:
    size = f.seek(0, 2)
    f.seek(max(0, size - len(END_MAGIC)))
    return f.read() == END_MAGIC


SCENARIO_ATTACHMENT = "scenario.toml"
POLICY_PREFIX = "policy/"
"""Attachment names: the scenario file as given, and ``policy/<file name>`` of an actor file."""


@dataclass(frozen=True)
class RecordedRun:
    """How a recording of ``swarm run`` was made: what re-running it or replaying one of its
    agents needs, all from the file."""

    text: str
    """The scenario file as attached."""
    source: str
    """Where the text came from (for the scenario's error messages)."""
    facts: RunFacts
    policy_name: str | None
    """The attached actor file's name (None: a built-in controller, nothing attached)."""
    policy_bytes: bytes | None

    @classmethod
    def of(cls, rec: Recording) -> RecordedRun:
        """The run facts of an open recording; ``RecordingError`` if it is not one of ``swarm run``."""
        run = rec.metadata().get(METADATA_NAME)
        attachments = rec.attachments()
        if run is None or SCENARIO_ATTACHMENT not in attachments:
            raise RecordingError(f"{rec.path}: no run metadata or scenario attachment; not a recording of swarm run")
        try:
            facts = RunFacts.from_metadata(run)
        except RunFactsError as exc:
            raise RecordingError(f"{rec.path}: {exc}") from None
        policy = next((a for name, a in attachments.items() if name.startswith(POLICY_PREFIX)), None)
        return cls(
            attachments[SCENARIO_ATTACHMENT].data.decode(),
            f"{rec.path}:{SCENARIO_ATTACHMENT}",
            facts,
            policy.name.removeprefix(POLICY_PREFIX) if policy else None,
            policy.data if policy else None,
        )

    @functools.cached_property
    def scenario(self) -> Scenario:
        """The attached scenario, parsed (``ConfigError`` if it is not valid), with the run's duration."""
        scenario = parse_scenario(self.text, source=self.source)
        return dataclasses.replace(scenario, duration_s=self.facts.duration_s)

    def policy(self, directory: Path) -> str:
        """The policy the agents flew: the attached actor written into ``directory`` (its path),
        or the scenario's built-in."""
        if self.policy_bytes is None or self.policy_name is None:
            return self.scenario.agents.policy
        path = directory / self.policy_name
        path.write_bytes(self.policy_bytes)
        return str(path)


def recorded_run(path: str | Path) -> RecordedRun:
    with Recording(path) as rec:
        return RecordedRun.of(rec)
