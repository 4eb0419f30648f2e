"""``swarm diff A B``: two recordings compared the way openpilot's process replay compares logs.

Topics are compared under their names relative to the run's prefix (``agent/0/state``, not
``swarm/<run>/agent/0/state``), so runs with different run ids compare. Per topic, in order:

1. the message counts;
2. the log times, message by message (order and timing);
3. the payloads, message by message: equal bytes are equal; otherwise JSON payloads are
   flattened to fields (``neighbours[1].position[0]``) and MAVLink datagrams are decoded to their
   frames (``frames[4].LOCAL_POSITION_NED.vx``, with ``type``, ``seq``, ``sysid`` and ``compid``
   per frame). Floats are equal when ``|a - b| <= max(abs_tol, rel_tol * max(|a|, |b|))``;
   integers, strings, booleans and the shape (missing fields, list lengths) must be equal.

Metadata records and attachments are compared too, as the pseudo-topics ``metadata/<name>`` and
``attachment/<name>``. Fields are skipped by ``IGNORE`` patterns, ``TOPIC_GLOB`` (a whole topic)
or ``TOPIC_GLOB:FIELD_GLOB``; the defaults skip what differs between any two runs (wall time,
host, pids, the run id, the software version).
"""

from __future__ import annotations

import fnmatch
import hashlib
import json
import math
import re
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from harness.recording.reader import Recording

DEFAULT_IGNORE = (
    "metadata/run_facts",
    "metadata/run:run_id",
    "metadata/run:software_version",
    "metadata/run:group_size",
    "metadata/summary:wall_s",
    "metadata/summary:real_time_factor",
    "metadata/summary:grouping.*",
)
"""What differs between two runs of the same scenario and seed whatever the software does (and
however the run was grouped into processes)."""
SHOWN = 20
"""Differences printed in the report; the full diff file has them all."""


@dataclass(frozen=True)
class Tolerance:
    abs_tol: float = 1e-6
    rel_tol: float = 1e-6

    def __post_init__(self) -> None:
        if not (self.abs_tol >= 0 and self.rel_tol >= 0):
            raise ValueError("tolerances must be >= 0")

    def close(self, a: float, b: float) -> bool:
        if math.isnan(a) or math.isnan(b):
            return math.isnan(a) and math.isnan(b)
        return abs(a - b) <= max(self.abs_tol, self.rel_tol * max(abs(a), abs(b)))


DEFAULT_TOLERANCE = Tolerance()
EXACT = Tolerance(0.0, 0.0)
"""What a lockstep re-run and a process replay are held to: they repeat bit for bit on any CPU."""


@dataclass(frozen=True)
class Difference:
    """One thing that differs. ``kind``: topic (only in one file), count, time, field."""

    kind: str
    topic: str
    index: int = -1
    """The message's position on its topic (-1: the topic as a whole)."""
    time_ns: int = -1
    field: str = ""
    a: Any = None
    b: Any = None

    def describe(self) -> str:
        at = f" #{self.index} @ {self.time_ns / 1e9:.3f} s" if self.index >= 0 else ""
        what = f" {self.field}:" if self.field else ""
        return f"{self.kind:<5} {self.topic}{at}{what} {_show(self.a)} | {_show(self.b)}"


def _show(value: Any) -> str:
    """A field's value in a line of the report (a MAVLink field of bytes, such as a payload, as
    ``write_jsonl`` has it)."""
    text = json.dumps(value, default=str) if not isinstance(value, str) else value
    return text if len(text) <= 60 else text[:57] + "..."


@dataclass
class TopicResult:
    count_a: int = 0
    count_b: int = 0
    differing: int = 0
    """Messages (or, for count and topic differences, 1) with at least one difference."""


@dataclass
class DiffResult:
    a: Path
    b: Path
    topics: dict[str, TopicResult] = field(default_factory=dict)
    differences: list[Difference] = field(default_factory=list)
    ignored: int = 0
    """Fields (or topics) skipped by the ignore patterns."""

    @property
    def equal(self) -> bool:
        return not self.differences

    def report(self, shown: int = SHOWN) -> str:
        width = max([len(t) for t in self.topics] + [5])
        lines = [f"A: {self.a}", f"B: {self.b}", f"{'topic':<{width}}  {'A':>7}  {'B':>7}  differing"]
        for name, t in self.topics.items():
            mark = f"{t.differing}" if t.differing else "-"
            lines.append(f"{name:<{width}}  {t.count_a:>7}  {t.count_b:>7}  {mark}")
        verdict = (
            "EQUAL"
            if self.equal
            else f"DIFFERENT: {len(self.differences)} differences in "
            f"{sum(1 for t in self.topics.values() if t.differing)} topics"
        )
        lines.append(
            f"{verdict} ({self.ignored} fields ignored); the earliest:"
            if not self.equal
            else f"{verdict} ({self.ignored} fields ignored)"
        )
        first = sorted(self.differences, key=lambda d: (d.time_ns, d.topic, d.index))[:shown]
        lines += [f"  {d.describe()}" for d in first]
        if len(self.differences) > shown:
            lines.append(f"  ... and {len(self.differences) - shown} more (the full diff file has them all)")
        return "\n".join(lines)

    def write_jsonl(self, path: Path) -> None:
        with open(path, "w") as f:
            for d in self.differences:
                f.write(json.dumps(asdict(d), default=str) + "\n")


# ----------------------------------------------------------------------------- comparing
def diff(
    path_a: str | Path,
    path_b: str | Path,
    tolerance: Tolerance = DEFAULT_TOLERANCE,
    ignore: tuple[str, ...] = DEFAULT_IGNORE,
) -> DiffResult:
    """Compare two recordings completely (see the module docstring)."""
    with Recording(path_a) as a, Recording(path_b) as b:
        return diff_streams(streams(a), streams(b), Path(path_a), Path(path_b), tolerance, ignore)


Stream = list[tuple[int, Any]]
"""One topic's messages: (log time, payload) in file order; payloads are bytes, or dicts for
the metadata and attachment pseudo-topics."""


def diff_streams(
    a: dict[str, Stream],
    b: dict[str, Stream],
    name_a: Path,
    name_b: Path,
    tolerance: Tolerance = DEFAULT_TOLERANCE,
    ignore: tuple[str, ...] = DEFAULT_IGNORE,
) -> DiffResult:
    """Compare two sets of topics (relative names -> messages), as ``diff`` does two files."""
    result = DiffResult(name_a, name_b)
    for topic in sorted(set(a) | set(b)):
        if _ignored(ignore, topic):
            result.ignored += 1
            continue
        _TopicDiff(topic, tolerance, ignore, result).run(a.get(topic), b.get(topic))
    return result


def streams(rec: Recording) -> dict[str, Stream]:
    """Every topic of ``rec`` by its name relative to the run prefix, with the metadata and
    attachment pseudo-topics."""
    prefix = rec.run_prefix() + "/"
    out: dict[str, Stream] = {name.removeprefix(prefix): [] for name in rec.topics}
    for m in rec.messages():
        out[m.topic.removeprefix(prefix)].append((m.log_time_ns, m.data))
    for name, values in rec.metadata().items():
        out[f"metadata/{name}"] = [(0, {k: _maybe_json(v) for k, v in values.items()})]
    for name, a in rec.attachments().items():
        out[f"attachment/{name}"] = [
            (
                a.log_time,
                {"media_type": a.media_type, "bytes": len(a.data), "sha256": hashlib.sha256(a.data).hexdigest()},
            )
        ]
    return out


def _maybe_json(text: str) -> Any:
    try:
        return json.loads(text)
    except ValueError:
        return text


def _ignored(patterns: tuple[str, ...], topic: str) -> bool:
    """Whether a pattern without a field part skips the whole ``topic``."""
    return any(fnmatch.fnmatchcase(topic, p) for p in patterns if ":" not in p)


class _TopicDiff:
    def __init__(self, topic: str, tolerance: Tolerance, ignore: tuple[str, ...], result: DiffResult) -> None:
        self.topic = topic
        self.tol = tolerance
        self.result = result
        self.stats = result.topics.setdefault(topic, TopicResult())
        globs = [field for t, sep, field in (p.partition(":") for p in ignore) if sep and fnmatch.fnmatchcase(topic, t)]
        self.skipped = re.compile("|".join(fnmatch.translate(g) for g in globs)).match if globs else None
        """Whether a field path is ignored on this topic (None: none is)."""

    def add(self, d: Difference) -> None:
        self.result.differences.append(d)

    def run(self, a: Stream | None, b: Stream | None) -> None:
        self.stats.count_a, self.stats.count_b = len(a or ()), len(b or ())
        if a is None or b is None:
            self.stats.differing = 1
            self.add(Difference("topic", self.topic, a=self.stats.count_a, b=self.stats.count_b))
            return
        if len(a) != len(b):
            self.stats.differing += 1
            self.add(Difference("count", self.topic, a=len(a), b=len(b)))
        for i, ((ta, pa), (tb, pb)) in enumerate(zip(a, b)):
            if ta != tb:
                self.stats.differing += 1
                self.add(Difference("time", self.topic, i, ta, a=ta, b=tb))
            elif pa != pb and self._fields(i, ta, pa, pb):
                self.stats.differing += 1

    def _fields(self, i: int, t_ns: int, pa: Any, pb: Any) -> bool:
        """Add the field differences of one message pair; True if there was one."""
        fa, fb = self._flatten(pa), self._flatten(pb)
        found = False
        for path in sorted(set(fa) | set(fb)):
            if self.skipped is not None and self.skipped(path):
                self.result.ignored += 1
                continue
            va, vb = fa.get(path, MISSING), fb.get(path, MISSING)
            if not (va == vb and type(va) is type(vb)) and not self._equal(va, vb):
                found = True
                self.add(Difference("field", self.topic, i, t_ns, path, _plain(va), _plain(vb)))
        return found

    def _flatten(self, payload: Any) -> dict[str, Any]:
        if isinstance(payload, bytes | bytearray):
            if "mavlink/" in self.topic:
                return dict(_frame_fields(payload))
            try:
                payload = json.loads(payload)
            except ValueError:
                return {"bytes": payload.hex()}
        return flatten(payload)

    def _equal(self, a: Any, b: Any) -> bool:
        if (
            isinstance(a, float)
            and isinstance(b, float | int)
            and not isinstance(b, bool)
            or isinstance(b, float)
            and isinstance(a, int)
            and not isinstance(a, bool)
        ):
            return self.tol.close(float(a), float(b))
        return type(a) is type(b) and a == b


class _Missing:
    def __repr__(self) -> str:
        return "<missing>"


MISSING = _Missing()
"""A field present in only one of the two messages."""


def _plain(value: Any) -> Any:
    return "<missing>" if value is MISSING else value


def flatten(value: Any, path: str = "") -> dict[str, Any]:
    """Leaf fields of a JSON value: ``a.b[2].c`` -> leaf (lists record their length as ``len``)."""
    out: dict[str, Any] = {}
    _flatten_into(out, value, path)
    return out


def _flatten_into(out: dict[str, Any], value: Any, path: str) -> None:
    if type(value) is dict:
        for k, v in value.items():
            _flatten_into(out, v, f"{path}.{k}" if path else k)
    elif type(value) is list:
        out[f"{path}.len" if path else "len"] = len(value)
        for i, v in enumerate(value):
            _flatten_into(out, v, f"{path}[{i}]")
    else:
        out[path] = value


def _frame_fields(data: bytes | bytearray) -> Iterator[tuple[str, Any]]:
    """The fields of the MAVLink frames of one datagram (robust: a bad frame is a BAD_DATA one)."""
    mav = mavlink.MAVLink(None)
    mav.robust_parsing = True
    frames = mav.parse_buffer(data) or []
    yield "frames.len", len(frames)
    for i, msg in enumerate(frames):
        head = f"frames[{i}]"
        kind = msg.get_type()
        yield f"{head}.type", kind
        yield f"{head}.seq", msg.get_seq()
        yield f"{head}.sysid", msg.get_srcSystem()
        yield f"{head}.compid", msg.get_srcComponent()
        for name in msg.get_fieldnames():
            value = getattr(msg, name)
            if isinstance(value, bytes):
                value = value.hex()
            elif isinstance(value, list):
                for j, item in enumerate(value):
                    yield f"{head}.{kind}.{name}[{j}]", item
                continue
            yield f"{head}.{kind}.{name}", value
