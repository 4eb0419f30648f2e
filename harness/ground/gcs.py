"""A small scripted pymavlink ground station (the demo and the tests use it).

One UDP socket; every wait is on a message from the vehicle, never a sleep.
"""

from __future__ import annotations

import socket
import subprocess
import sys
import tempfile
import time
from collections import deque
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from pymavlink.dialects.v20 import common as mavlink

from contracts.errors import LinkTimeout
from harness.run.ports import free_udp_port
from harness.run.supervise import stop_process
from vehicles.config import VehicleOptions

M = mavlink


class GroundStation:
    """Listens on ``port`` (where the vehicle sends) and talks to the vehicle at ``vehicle_port``."""

    def __init__(self, port: int, vehicle_port: int, system_id: int = 255, component_id: int = 190) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.vehicle = ("127.0.0.1", vehicle_port)
        self.mav = M.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        self.log: deque[mavlink.MAVLink_message] = deque(maxlen=100_000)
        self._syncs = 0

    def close(self) -> None:
        self.sock.close()

    def send(self, msg: mavlink.MAVLink_message) -> None:
        frame = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        self.sock.sendto(frame, self.vehicle)

    def send_raw(self, data: bytes) -> None:
        self.sock.sendto(data, self.vehicle)

    def recv(self, timeout: float) -> list[mavlink.MAVLink_message]:
        self.sock.settimeout(max(timeout, 1e-4))
        try:
            data, _ = self.sock.recvfrom(65535)
        except (socket.timeout, ConnectionRefusedError):
            return []
        msgs = [m for m in (self.mav.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]
        self.log.extend(msgs)
        return msgs

    def wait(
        self, mtype: str, timeout: float = 5.0, condition: Callable[[mavlink.MAVLink_message], bool] | None = None
    ) -> mavlink.MAVLink_message:
        """The next message of type ``mtype`` satisfying ``condition``; ``LinkTimeout`` otherwise."""
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            for m in self.recv(left):
                if m.get_type() == mtype and (condition is None or condition(m)):
                    return m
        raise LinkTimeout(f"no {mtype} within {timeout} s")

    def command(self, command: int, *params: float, target: int = 1, timeout: float = 3.0, attempts: int = 1) -> int:
        """Send COMMAND_LONG and return the ACK's result; resend up to ``attempts`` times (UDP
        may drop it, as MAVSDK knows: it resends 4 times)."""
        p = list(params) + [0.0] * (7 - len(params))
        for attempt in range(attempts):
            self.send(self.mav.command_long_encode(target, 1, command, attempt, *p))
            try:
                return self.wait("COMMAND_ACK", timeout / attempts, lambda a: a.command == command).result
            except LinkTimeout:
                if attempt == attempts - 1:
                    raise
        raise LinkTimeout("attempts must be >= 1")

    def sync(self, timeout: float = 5.0, attempts: int = 5) -> None:
        """Wait until the vehicle has answered everything sent before: a TIMESYNC with a fresh
        ``ts1`` goes after it, and UDP on one host keeps order, so once its answer is here every
        earlier answer is too (and lies in ``log``, not in the way of the next ``wait``)."""
        for attempt in range(attempts):
            self._syncs += 1
            stamp = (time.monotonic_ns() << 8 | self._syncs % 256) & (2**63 - 1)
            self.send(self.mav.timesync_encode(0, stamp))
            try:
                self.wait("TIMESYNC", timeout / attempts, _answering(stamp))
                return
            except LinkTimeout:
                if attempt == attempts - 1:
                    raise

    def set_mode_px4(self, main: int, sub: int = 0) -> int:
        return self.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)

    def velocity(
        self,
        vn: float,
        ve: float,
        vd: float,
        frame: int = M.MAV_FRAME_LOCAL_NED,
        mask: int = 3527,
        yaw: float = 0.0,
        target: int = 1,
    ) -> None:
        self.send(
            self.mav.set_position_target_local_ned_encode(
                0, target, 1, frame, mask, 0, 0, 0, vn, ve, vd, 0, 0, 0, yaw, 0
            )
        )

    def statustexts(self) -> list[str]:
        return [m.text for m in self.log if m.get_type() == "STATUSTEXT"]


def _answering(ts1: int) -> Callable[[mavlink.MAVLink_message], bool]:
    """Whether a TIMESYNC answers the request stamped ``ts1``."""
    return lambda m: m.ts1 == ts1


@contextmanager
def vehicle_process(*args: str, vehicle_id: int = 0) -> Iterator[tuple[subprocess.Popen, GroundStation]]:
    """A vehicle subprocess on fresh ports and a ground station at its target; both stopped after.
    ``args``: more of the vehicle's command line (``"--persona", "ardupilot"``), as a user types it.

    Yields once the vehicle's first HEARTBEAT has arrived.
    """
    gcs_port, vehicle_port = free_udp_port(), free_udp_port()
    where = VehicleOptions(id=vehicle_id, bind=("127.0.0.1", vehicle_port), target=("127.0.0.1", gcs_port))
    cmd = [sys.executable, "-m", "vehicles", *where.to_argv(), *args]
    gcs = GroundStation(gcs_port, vehicle_port)
    log = tempfile.TemporaryFile()  # a file, not a pipe: a chatty child can never block on it
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=log, start_new_session=True)
    try:
        gcs.wait("HEARTBEAT", timeout=20.0)
        yield proc, gcs
    finally:
        stop_process(proc)
        gcs.close()
        log.close()
