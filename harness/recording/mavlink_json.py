"""``swarm export FILE --mavlink-json OUT.mcap``: every recorded MAVLink message decoded, as JSON
with a JSON schema per message type, so that Foxglove (or any MCAP viewer) shows and plots its
fields.

A recording keeps each link as it crossed the wire (``vehicle/<i>/mavlink/{in,out}``, encoding
``mavlink2``, MAVLink 2 frames as one datagram): the bytes are the reference, and no viewer
decodes them. The export decodes them with pymavlink's common dialect into one topic per message
type, ``vehicle/<i>/mavlink/<in|out>/<NAME>``, each message its fields plus ``_sysid``,
``_compid`` and ``_seq``; arrays stay arrays, char arrays become strings. The schemas come from
pymavlink's own field tables (types, array lengths, units), so they match what is decoded.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from harness.recording.reader import Recording
from harness.recording.writer import McapWriter

LINK_TOPIC = re.compile(r"vehicle/(\d+)/mavlink/(in|out)$")
INTEGER_TYPES = {"int8_t", "uint8_t", "int16_t", "uint16_t", "int32_t", "uint32_t", "int64_t", "uint64_t"} | {
    "uint8_t_mavlink_version"  # HEARTBEAT.mavlink_version, as pymavlink types it
}


def message_schema(msg: mavlink.MAVLink_message) -> dict:
    """The JSON schema of one message type, from pymavlink's field tables."""
    props: dict[str, dict] = {
        "_sysid": {"type": "integer"},
        "_compid": {"type": "integer"},
        "_seq": {"type": "integer"},
    }
    units = getattr(msg, "fieldunits_by_name", {})
    for name, ftype, length in zip(msg.fieldnames, msg.fieldtypes, _lengths_by_name(msg)):
        if ftype == "char":
            prop: dict[str, Any] = {"type": "string"}
        else:
            item = {"type": "integer"} if ftype in INTEGER_TYPES else {"type": ["number", "null"]}  # NaN: null
            prop = item if length == 0 else {"type": "array", "items": item, "maxItems": length}
        if units.get(name):
            prop["description"] = units[name]
        props[name] = prop
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": f"mavlink.{msg.get_type()}",
        "type": "object",
        "properties": props,
    }


def _lengths_by_name(msg: mavlink.MAVLink_message) -> list[int]:
    """pymavlink lists types in declaration order but array lengths in wire order."""
    order = {name: i for i, name in enumerate(msg.ordered_fieldnames)}
    return [msg.array_lengths[order[name]] for name in msg.fieldnames]


def message_json(msg: mavlink.MAVLink_message) -> dict:
    out: dict[str, Any] = {"_sysid": msg.get_srcSystem(), "_compid": msg.get_srcComponent(), "_seq": msg.get_seq()}
    for name in msg.fieldnames:
        value = getattr(msg, name)
        if isinstance(value, bytes):
            value = value.decode("ascii", errors="replace")
        elif isinstance(value, float) and value != value:  # NaN: JSON has none
            value = None
        elif isinstance(value, list):
            value = [None if isinstance(v, float) and v != v else v for v in value]
        out[name] = value
    return out


def export_mavlink_json(path: Path, out: Path) -> dict[str, int]:
    """Write the decoded messages of ``path`` to ``out``; how many of each topic."""
    counts: dict[str, int] = {}
    with Recording(path) as rec, McapWriter(out) as writer:
        prefix = rec.run_prefix() + "/"
        links = [t for t in rec.topics if LINK_TOPIC.search(t.removeprefix(prefix))]
        parsers: dict[str, mavlink.MAVLink] = {}
        for m in rec.messages(links):
            parser = parsers.setdefault(m.topic, _parser())
            for msg in parser.parse_buffer(m.data) or []:
                if msg.get_type() == "BAD_DATA":
                    continue
                topic = f"{m.topic}/{msg.get_type()}"
                if topic not in counts:  # its schema once, at its first message
                    writer.channel(topic, f"mavlink.{msg.get_type()}", message_schema(msg))
                    counts[topic] = 0
                writer.write_json(topic, m.log_time_ns, message_json(msg))
                counts[topic] += 1
    return counts


def _parser() -> mavlink.MAVLink:
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    return parser


__all__ = ["export_mavlink_json", "message_json", "message_schema"]
