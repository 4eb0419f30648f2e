"""``swarm export FILE --tlog DIR``: each vehicle's MAVLink traffic as a telemetry log (.tlog).

The format MAVProxy and QGroundControl write and pymavlink's ``mavutil`` reads (``mavlogdump.py``,
MAVExplorer): for every frame, an 8-byte big-endian timestamp in microseconds since the Unix
epoch, then the frame as it crossed the link. Both directions of a vehicle's link go into one
file in time order (at equal times its telemetry first: in lockstep the vehicle sends the
telemetry of t_k before its agent answers it). Timestamps are the vehicles' own Unix time, the
one their SYSTEM_TIME reports (a fixed epoch plus simulated time), so both agree in the tools.
"""

from __future__ import annotations

import re
import struct
from collections import defaultdict
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from harness.recording.reader import Recording
from vehicles.autopilot.telemetry import EPOCH_US

TIMESTAMP = struct.Struct(">Q")
LINK_TOPIC = re.compile(r"vehicle/(\d+)/mavlink/(in|out)$")
DIRECTION_ORDER = {"out": 0, "in": 1}
"""At equal times: the vehicle's telemetry, then its agent's answer."""


def frames_of(datagram: bytes) -> list[bytes]:
    """The raw frames of one datagram (what does not parse is left out)."""
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    return [bytes(m.get_msgbuf()) for m in parser.parse_buffer(datagram) or [] if m.get_type() != "BAD_DATA"]


def export_tlogs(path: Path, out_dir: Path) -> dict[int, Path]:
    """Write ``out_dir/vehicle_<i>.tlog`` for every vehicle with recorded MAVLink; their paths by index."""
    entries: dict[int, list[tuple[int, int, bytes]]] = defaultdict(list)
    with Recording(path) as rec:
        prefix = rec.run_prefix() + "/"
        links = [t for t in rec.topics if LINK_TOPIC.search(t.removeprefix(prefix))]
        for m in rec.messages(links):
            found = LINK_TOPIC.search(m.topic.removeprefix(prefix))
            if found is None:  # rec.messages gave only the topics that matched
                continue
            index, direction = found.groups()
            for frame in frames_of(m.data):
                entries[int(index)].append((m.log_time_ns, DIRECTION_ORDER[direction], frame))
    out_dir.mkdir(parents=True, exist_ok=True)
    written = {}
    for index, items in sorted(entries.items()):
        items.sort(key=lambda e: (e[0], e[1]))  # stable: each direction keeps its order
        target = out_dir / f"vehicle_{index}.tlog"
        with open(target, "wb") as f:
            for t_ns, _, frame in items:
                f.write(TIMESTAMP.pack(EPOCH_US + t_ns // 1000))
                f.write(frame)
        written[index] = target
    return written
