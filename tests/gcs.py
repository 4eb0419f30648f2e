"""A minimal pymavlink ground station for tests: one UDP socket, waits on messages, not sleeps."""

from __future__ import annotations

import math
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from contextlib import contextmanager
from collections.abc import Iterator

from pymavlink.dialects.v20 import common as mavlink

M = mavlink


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class GroundStation:
    """Listens on ``port`` (where the vehicle sends) and talks to the vehicle at ``vehicle_port``."""

    def __init__(self, port: int, vehicle_port: int, system_id: int = 255, component_id: int = 190) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.vehicle = ("127.0.0.1", vehicle_port)
        self.mav = M.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        self.log: list[mavlink.MAVLink_message] = []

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

    def wait(self, mtype: str, timeout: float = 5.0,
             condition: Callable[[mavlink.MAVLink_message], bool] | None = None) -> mavlink.MAVLink_message:
        """The next message of type ``mtype`` satisfying ``condition``; AssertionError on timeout."""
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            for m in self.recv(left):
                if m.get_type() == mtype and (condition is None or condition(m)):
                    return m
        raise AssertionError(f"no {mtype} within {timeout} s")

    def command(self, command: int, *params: float, target: int = 1, timeout: float = 3.0, attempts: int = 1) -> int:
        """Send COMMAND_LONG and return the ACK's result; resend up to ``attempts`` times (UDP
        may drop it, as MAVSDK knows: it resends 4 times)."""
        p = list(params) + [0.0] * (7 - len(params))
        for attempt in range(attempts):
            self.send(self.mav.command_long_encode(target, 1, command, attempt, *p))
            try:
                return self.wait("COMMAND_ACK", timeout / attempts, lambda a: a.command == command).result
            except AssertionError:
                if attempt == attempts - 1:
                    raise
        raise AssertionError("unreachable")

    def set_mode_px4(self, main: int, sub: int = 0) -> int:
        return self.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)

    def velocity(self, vn: float, ve: float, vd: float, frame: int = M.MAV_FRAME_LOCAL_NED,
                 mask: int = 3527, yaw: float = 0.0, target: int = 1) -> None:
        self.send(self.mav.set_position_target_local_ned_encode(0, target, 1, frame, mask, 0, 0, 0, vn, ve, vd,
                                                                 0, 0, 0, yaw, 0))

    def statustexts(self) -> list[str]:
        return [m.text for m in self.log if m.get_type() == "STATUSTEXT"]


@contextmanager
def vehicle_process(*args: str, vehicle_id: int = 0) -> Iterator[tuple[subprocess.Popen, GroundStation]]:
    """A vehicle subprocess on fresh ports and a ground station at its target; both stopped after."""
    gcs_port, vehicle_port = free_udp_port(), free_udp_port()
    cmd = [sys.executable, "-m", "vehicles", "--id", str(vehicle_id), "--bind", f"127.0.0.1:{vehicle_port}",
           "--target", f"127.0.0.1:{gcs_port}", *args]
    gcs = GroundStation(gcs_port, vehicle_port)
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    try:
        gcs.wait("HEARTBEAT", timeout=20.0)
        yield proc, gcs
    finally:
        stop_process(proc)
        gcs.close()


def stop_process(proc: subprocess.Popen, timeout: float = 5.0) -> None:
    """SIGINT, then SIGTERM, then SIGKILL."""
    import signal

    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        if proc.poll() is not None:
            break
        proc.send_signal(sig)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            continue
    for stream in (proc.stdout, proc.stderr):
        if stream:
            stream.close()


def fly_to_height(gcs: GroundStation, height: float = 2.5) -> None:
    """Wait for the estimator, arm, take off (PX4 persona) and wait until hovering."""
    gcs.wait("SYS_STATUS", 10, lambda m: m.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK)
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert gcs.command(M.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 7)) == M.MAV_RESULT_ACCEPTED
    gcs.wait("EXTENDED_SYS_STATE", 20, lambda m: m.landed_state == M.MAV_LANDED_STATE_IN_AIR)
