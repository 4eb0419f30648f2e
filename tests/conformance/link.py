"""One MAVLink link to an autopilot, as a conformance dialogue speaks it: real firmware (PX4 SITL,
ArduCopter SITL) or the emulator's persona, the same calls for each."""

from __future__ import annotations

import struct
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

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
    heartbeat: M.MAVLink_heartbeat_message | None = None
    """The autopilot's last HEARTBEAT."""
    received: int = 0
    """Messages from the autopilot so far."""
    latest: dict[str, tuple[int, M.MAVLink_message]] = field(default_factory=dict)
    """The last message of each type, with its number (``received`` when it came)."""

    def __post_init__(self) -> None:
        device = self.url.replace("udpin://", "udpin:").replace("tcpout://", "tcp:")
        self.conn = mavutil.mavlink_connection(device, source_system=GCS_SYSTEM, retries=100)

    def close(self) -> None:
        self.conn.close()

    @property
    def target(self) -> tuple[int, int]:
        return self.conn.target_system, self.conn.target_component

    def recv(
        self, types: tuple[str, ...], timeout_s: float, done: Callable[[M.MAVLink_message], bool] = lambda m: True
    ) -> M.MAVLink_message | None:
        """The first message of ``types`` from the autopilot for which ``done`` holds, within
        ``timeout_s``; None after it."""
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            msg = self.conn.recv_match(blocking=True, timeout=min(left, 0.2))
            if msg is None or msg.get_srcSystem() != self.conn.target_system and self.heartbeat is not None:
                continue
            kind = msg.get_type()
            self.received += 1
            self.latest[kind] = (self.received, msg)
            if kind == "STATUSTEXT":
                self.texts.append((msg.severity, msg.text))
            elif kind == "HEARTBEAT" and msg.autopilot != M.MAV_AUTOPILOT_INVALID:
                self.heartbeat = msg
            if kind in types and done(msg):
                return msg
        return None

    def since(self, kind: str, mark: int, timeout_s: float) -> M.MAVLink_message | None:
        """A message of ``kind`` that came after message number ``mark`` (already, or within ``timeout_s``)."""
        seen = self.latest.get(kind)
        if seen is not None and seen[0] > mark:
            return seen[1]
        return self.recv((kind,), timeout_s)

    def wait_heartbeat(self, timeout_s: float = 60.0) -> M.MAVLink_heartbeat_message:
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

    def texts_since(self, mark: int) -> list[str]:
        return [t for _, t in self.texts[mark:]]

    def param_value(self, msg: M.MAVLink_message, bytewise: bool) -> float | int:
        """PARAM_VALUE's value: an integer type's bytes in the float (PX4, ``bytewise``) or the
        integer as a float (ArduPilot)."""
        if msg.param_type not in INT_TYPES:
            return float(msg.param_value)
        if bytewise:
            return struct.unpack("<i", struct.pack("<f", msg.param_value))[0]
        return int(msg.param_value)
