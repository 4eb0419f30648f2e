"""One MAVLink link to an autopilot, as a conformance dialogue speaks it: real firmware (PX4 SITL,
ArduCopter SITL) or the emulator's persona, the same calls for each."""

from __future__ import annotations

import struct
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from contracts.geo import Home

M = mavlink
GCS_SYSTEM = 245
"""The dialogues speak as a ground station of this system id."""
INT_TYPES = {M.MAV_PARAM_TYPE_INT8, M.MAV_PARAM_TYPE_UINT8, M.MAV_PARAM_TYPE_INT16, M.MAV_PARAM_TYPE_UINT16}
INT_TYPES |= {M.MAV_PARAM_TYPE_INT32, M.MAV_PARAM_TYPE_UINT32}


@dataclass
class Link:
    """A pymavlink connection to one autopilot: its HEARTBEATs and STATUSTEXTs kept as they come."""

    url: str
    conn: mavutil.mavfile = field(init=False)
    texts: list[tuple[int, str]] = field(default_factory=list)
    """(severity, text) of every STATUSTEXT so far."""
    heartbeat: mavlink.MAVLink_heartbeat_message | None = None
    """The autopilot's last HEARTBEAT."""
    received: int = 0
    """Messages from the autopilot so far."""
    latest: dict[str, tuple[int, mavlink.MAVLink_message]] = field(default_factory=dict)
    """The last message of each type, with its number (``received`` when it came)."""
    counts: Counter[str] = field(default_factory=Counter)
    """Messages from the autopilot so far, by type."""
    beating: bool = False
    """Send a ground station's HEARTBEAT every second while reading (the link-loss failsafes watch it)."""
    _beat_due: float = 0.0

    def __post_init__(self) -> None:
        device = self.url.replace("udpin://", "udpin:").replace("tcpout://", "tcp:")
        self.conn = mavutil.mavlink_connection(device, source_system=GCS_SYSTEM, retries=100)

    def close(self) -> None:
        self.conn.close()

    @property
    def target(self) -> tuple[int, int]:
        return self.conn.target_system, self.conn.target_component

    def recv(
        self, types: tuple[str, ...], timeout_s: float, done: Callable[[mavlink.MAVLink_message], bool] = lambda m: True
    ) -> mavlink.MAVLink_message | None:
        """The first message of ``types`` from the autopilot for which ``done`` holds, within
        ``timeout_s``; None after it."""
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            self._beat()
            msg = self.conn.recv_match(blocking=True, timeout=min(left, 0.2))
            if msg is None or msg.get_srcSystem() != self.conn.target_system and self.heartbeat is not None:
                continue
            kind = msg.get_type()
            self.received += 1
            self.counts[kind] += 1
            self.latest[kind] = (self.received, msg)
            if kind == "STATUSTEXT":
                self.texts.append((msg.severity, msg.text))
            elif kind == "HEARTBEAT" and msg.autopilot != M.MAV_AUTOPILOT_INVALID:
                self.heartbeat = msg
            if kind in types and done(msg):
                return msg
        return None

    def _beat(self) -> None:
        now = time.monotonic()
        if self.beating and now >= self._beat_due:
            self.conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE)
            self._beat_due = now + 1.0

    def since(self, kind: str, mark: int, timeout_s: float) -> mavlink.MAVLink_message | None:
        """A message of ``kind`` that came after message number ``mark`` (already, or within ``timeout_s``)."""
        seen = self.latest.get(kind)
        if seen is not None and seen[0] > mark:
            return seen[1]
        return self.recv((kind,), timeout_s)

    def wait_heartbeat(self, timeout_s: float = 60.0) -> mavlink.MAVLink_heartbeat_message:
        msg = self.conn.wait_heartbeat(timeout=timeout_s)
        assert msg is not None, f"no HEARTBEAT from {self.url} in {timeout_s:g} s"
        self.heartbeat = msg
        return msg

    def pump(self, seconds: float) -> None:
        """Read what comes for ``seconds`` (keeping the heartbeats and texts)."""
        self.recv((), seconds)

    def command(self, command: int, *params: float, timeout_s: float = 3.0) -> int | None:
        """COMMAND_LONG with up to seven params; the result of its COMMAND_ACK, None without one."""
        p = [*params, *[0.0] * (7 - len(params))]
        self.conn.mav.command_long_send(*self.target, command, 0, *p)
        ack = self.recv(("COMMAND_ACK",), timeout_s, lambda m: m.command == command)
        return None if ack is None else int(ack.result)

    def home(self) -> Home:
        """The autopilot's HOME_POSITION (asked for with REQUEST_MESSAGE every second until it has one)."""
        msg = None
        deadline = time.monotonic() + 60.0
        while msg is None and time.monotonic() < deadline:
            mark = self.received
            self.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION)
            msg = self.since("HOME_POSITION", mark, 1.0)
        assert msg is not None, "no HOME_POSITION"
        return Home(msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1000.0)

    def texts_since(self, mark: int) -> list[str]:
        return [t for _, t in self.texts[mark:]]

    def set_param(self, name: str, value: float, bytewise: bool, timeout_s: float = 3.0) -> float | int | None:
        """PARAM_SET of ``name`` (its type as the autopilot reports it); the value its PARAM_VALUE
        then says, None without one."""
        mav, wanted = self.conn.mav, name.encode()

        def is_name(m: mavlink.MAVLink_message) -> bool:
            return bool(m.param_id == name)

        mav.param_request_read_send(*self.target, wanted, -1)
        current = self.recv(("PARAM_VALUE",), timeout_s, is_name)
        if current is None:
            return None
        kind = current.param_type
        raw = struct.unpack("<f", struct.pack("<i", int(value)))[0] if bytewise and kind in INT_TYPES else value
        mav.param_set_send(*self.target, wanted, raw, kind)
        answer = self.recv(("PARAM_VALUE",), timeout_s, is_name)
        return None if answer is None else self.param_value(answer, bytewise)

    def param_value(self, msg: mavlink.MAVLink_message, bytewise: bool) -> float | int:
        """PARAM_VALUE's value: an integer type's bytes in the float (PX4, ``bytewise``) or the
        integer as a float (ArduPilot)."""
        if msg.param_type not in INT_TYPES:
            return float(msg.param_value)
        if bytewise:
            return struct.unpack("<i", struct.pack("<f", msg.param_value))[0]
        return int(msg.param_value)


@dataclass(frozen=True)
class Item:
    """A mission item as MISSION_ITEM_INT carries it (global frame, relative altitude)."""

    command: int
    lat_e7: int = 0
    lon_e7: int = 0
    alt_m: float = 0.0
    params: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    frame: int = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


def upload(link: Link, items: list[Item], timeout_s: float = 5.0) -> int | None:
    """The mission protocol's upload: MISSION_COUNT, each item as it is asked for; MISSION_ACK's
    type, None without one."""
    mav = link.conn.mav
    mav.mission_count_send(*link.target, len(items), M.MAV_MISSION_TYPE_MISSION)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = link.recv(("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"), 1.0)
        if msg is None:
            continue
        if msg.get_type() == "MISSION_ACK":
            return int(msg.type)
        if 0 <= msg.seq < len(items):
            it = items[msg.seq]
            mav.mission_item_int_send(*link.target, msg.seq, it.frame, it.command, 0, 1, *it.params,
                                      it.lat_e7, it.lon_e7, it.alt_m, M.MAV_MISSION_TYPE_MISSION)  # fmt: skip
    return None


def download(link: Link, timeout_s: float = 5.0) -> list[Item] | None:
    """The mission protocol's download: MISSION_REQUEST_LIST, each item asked for, MISSION_ACK."""
    mav = link.conn.mav
    mav.mission_request_list_send(*link.target, M.MAV_MISSION_TYPE_MISSION)
    count = link.recv(("MISSION_COUNT",), timeout_s)
    if count is None:
        return None
    items = []
    for seq in range(count.count):
        mav.mission_request_int_send(*link.target, seq, M.MAV_MISSION_TYPE_MISSION)
        msg = link.recv(("MISSION_ITEM_INT",), timeout_s, _is_item(seq))
        if msg is None:
            return None
        params = (float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4))
        items.append(Item(msg.command, msg.x, msg.y, float(msg.z), params, msg.frame))
    mav.mission_ack_send(*link.target, M.MAV_MISSION_ACCEPTED, M.MAV_MISSION_TYPE_MISSION)
    return items


def _is_item(seq: int) -> Callable[[mavlink.MAVLink_message], bool]:
    return lambda m: bool(m.seq == seq)
