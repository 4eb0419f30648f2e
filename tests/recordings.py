"""Helpers for tests that make or alter recordings."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from contracts.messages import MAVLINK_ENCODING, MAVLINK_SCHEMA, canonical_json, schema_for
from harness.recording.reader import Recording
from harness.recording.run_facts import METADATA_NAME, Clock, RunFacts
from harness.recording.writer import McapWriter

PREFIX = "swarm/t"


def frames(*msgs: mavlink.MAVLink_message, system: int = 1) -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=system, srcComponent=1)
    return b"".join(m.pack(mav) for m in msgs)


def position(t_ms: int, x: float) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_local_position_ned_message(t_ms, x, 0.0, -3.0, 1.0, 0.0, 0.0)


def write_swarm_file(
    path: Path,
    ticks: int = 20,
    x0: float = 0.0,
    clock: Clock = "lockstep",
    extra: Callable[[McapWriter], None] | None = None,
) -> None:
    """A small recording shaped like ``swarm run``'s: truth and raw MAVLink of one vehicle, the clock."""
    with McapWriter(path) as rec:
        facts = RunFacts(
            scenario="t",
            seed=1,
            clock=clock,
            software_version="test",
            period_s=0.1,
            duration_s=2.0,
            group_size=1,
            vehicles=1,
            policy="builtin:pace",
            run_id="t",
        )
        rec.metadata(METADATA_NAME, facts.to_metadata())
        rec.attach("scenario.toml", "application/toml", b'name = "t"\n')
        for rel in ("clock", "vehicle/0/truth"):
            rec.channel(f"{PREFIX}/{rel}", *schema_for(rel)[:2])
        rec.channel(f"{PREFIX}/vehicle/0/mavlink/out", MAVLINK_SCHEMA, None, MAVLINK_ENCODING)
        for k in range(ticks):
            t = k * 100_000_000
            x = x0 + 0.5 * k
            rec.write_json(f"{PREFIX}/clock", t, {"t_ns": t, "tick": k})
            rec.write_json(
                f"{PREFIX}/vehicle/0/truth",
                t,
                {
                    "t_ns": t,
                    "position": [x, 0.0, -3.0],
                    "velocity": [1.0, 0.0, 0.0],
                    "attitude": [0.0, 0.0, 0.0],
                    "armed": True,
                    "mode": "OFFBOARD",
                    "on_ground": False,
                    "payload_kg": 0.0,
                    "refused_datagrams": 0,
                    "refused_frames": 0,
                },
            )
            rec.write(f"{PREFIX}/vehicle/0/mavlink/out", t, frames(position(k * 100, x)))
        if extra is not None:
            extra(rec)


def copy_changed(
    source: Path, target: Path, change: Callable[[str, int, bytes], bytes], attachments: dict[str, bytes] | None = None
) -> None:
    """Copy a recording, passing every message's payload through ``change(topic, time, data)``
    and replacing the named ``attachments``' contents."""
    replaced = attachments or {}
    with Recording(source) as rec, McapWriter(target) as out:
        for name, values in rec.metadata().items():
            out.metadata(name, values)
        for a in rec.attachments().values():
            out.attach(a.name, a.media_type, replaced.get(a.name, a.data), a.log_time)
        for topic in rec.topics.values():
            schema = rec.schema(topic.name)
            out.channel(topic.name, topic.schema_name, schema, topic.message_encoding)
        for m in rec.messages():
            out.write(m.topic, m.log_time_ns, change(m.topic, m.log_time_ns, m.data))


def json_bytes(obj: object) -> bytes:
    return canonical_json(obj)


def copy_with_one_change(
    source: Path, target: Path, topic_suffix: str, t_ns: int, edit: Callable[[dict], None]
) -> None:
    """Copy a recording with the JSON message on the topic ending in ``topic_suffix`` at
    ``t_ns`` changed in place by ``edit``."""

    def change(topic: str, t: int, data: bytes) -> bytes:
        if not (topic.endswith(topic_suffix) and t == t_ns):
            return data
        message = json.loads(data)
        edit(message)
        return canonical_json(message)

    copy_changed(source, target, change)
