"""The emulated vehicle serves MAVLink on TCP (as ArduPilot SITL serves tcp:5760) and on a
serial line (a pseudo-terminal pair stands in for the wire), beside its UDP link."""

from __future__ import annotations

import os
import select
import socket
import time
from collections.abc import Callable

import pytest
from pymavlink.dialects.v20 import common as mavlink

from contracts.errors import ConfigError
from harness.ground.gcs import vehicle_process
from harness.run.ports import free_port
from vehicles.config import VehicleOptions, VehicleProcessConfig

M = mavlink


class StreamClient:
    """A ground station on a byte stream: ``write`` and ``read`` of the transport, one parser."""

    def __init__(self, write: Callable[[bytes], object], read: Callable[[], bytes]) -> None:
        self.write, self.read = write, read
        self.mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
        self.mav.robust_parsing = True
        self.backlog: list[mavlink.MAVLink_message] = []
        """Parsed and not yet waited for (one read may hold the answer and what follows it)."""

    def wait(
        self,
        mtype: str,
        timeout: float = 10.0,
        condition: Callable[[mavlink.MAVLink_message], object] | None = None,
    ) -> mavlink.MAVLink_message:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            while self.backlog:
                m = self.backlog.pop(0)
                if m.get_type() == mtype and (condition is None or condition(m)):
                    return m
            try:
                data = self.read()
            except (BlockingIOError, socket.timeout):
                data = b""
            self.backlog += [m for m in self.mav.parse_buffer(data) or [] if m.get_type() != "BAD_DATA"]
        raise AssertionError(f"no {mtype} within {timeout} s")

    def command(self, command: int, *params: float) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        self.write(self.mav.command_long_encode(1, 1, command, 0, *p).pack(self.mav))
        return self.wait("COMMAND_ACK", condition=lambda a: a.command == command).result


def _tcp_client(port: int) -> tuple[socket.socket, StreamClient]:
    conn = socket.create_connection(("127.0.0.1", port), timeout=10.0)
    conn.settimeout(0.2)
    return conn, StreamClient(conn.sendall, lambda: conn.recv(4096))


def test_a_vehicle_serves_mavlink_to_tcp_clients_as_sitl_does() -> None:
    port = free_port()
    with vehicle_process("--tcp", f"127.0.0.1:{port}") as (proc, udp):
        first, a = _tcp_client(port)
        second, b = _tcp_client(port)
        try:
            assert a.wait("HEARTBEAT").autopilot == M.MAV_AUTOPILOT_PX4
            assert b.wait("HEARTBEAT").get_srcSystem() == 1
            assert a.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == M.MAV_RESULT_ACCEPTED
            a.wait("AUTOPILOT_VERSION")
            first.close()  # one client goes; the others and UDP are served on
            assert b.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
            assert udp.wait("HEARTBEAT", timeout=3.0, condition=lambda h: h.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
            assert proc.poll() is None
        finally:
            first.close()
            second.close()


def test_a_frame_split_across_tcp_segments_is_still_one_frame() -> None:
    port = free_port()
    with vehicle_process("--tcp", f"127.0.0.1:{port}"):
        conn, client = _tcp_client(port)
        try:
            client.wait("HEARTBEAT")
            frame = client.mav.command_long_encode(
                1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0
            ).pack(client.mav)
            conn.sendall(b"\x00garbage" + frame[:7])
            client.wait("HEARTBEAT")  # the vehicle has read the first part by now
            conn.sendall(frame[7:])
            assert client.wait("COMMAND_ACK").result == M.MAV_RESULT_ACCEPTED
        finally:
            conn.close()


@pytest.mark.parametrize(
    "persona, autopilot", [("px4", M.MAV_AUTOPILOT_PX4), ("ardupilot", M.MAV_AUTOPILOT_ARDUPILOTMEGA)]
)
def test_a_vehicle_speaks_mavlink_on_a_serial_line(persona: str, autopilot: int) -> None:
    master, slave = os.openpty()
    device = os.ttyname(slave)
    os.set_blocking(master, False)
    try:
        with vehicle_process("--persona", persona, "--serial", f"{device}:115200") as (proc, _):
            client = StreamClient(lambda data: os.write(master, data), lambda: _read(master))
            assert client.wait("HEARTBEAT").autopilot == autopilot
            assert (
                client.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == M.MAV_RESULT_ACCEPTED
            )
            assert proc.poll() is None
    finally:
        os.close(master)
        os.close(slave)


def _read(fd: int) -> bytes:
    """What the pty has, waiting up to 0.2 s for it to become readable."""
    ready, _, _ = select.select([fd], [], [], 0.2)
    return os.read(fd, 4096) if ready else b""


def test_streams_are_for_the_wall_clock_only() -> None:
    with pytest.raises(ConfigError, match="wall clock"):
        VehicleProcessConfig(vehicle=VehicleOptions(tcp=("127.0.0.1", 5760)), bus="b", lockstep_s=0.1).vehicle_config(
            VehicleOptions(tcp=("127.0.0.1", 5760))
        )


@pytest.mark.parametrize("argv", [["--serial=/dev/ttyUSB0:12345"], ["--serial=ttyUSB0"], ["--tcp=nohost"]])
def test_a_bad_stream_option_is_a_usage_error(argv: list[str]) -> None:
    with pytest.raises(SystemExit):
        VehicleOptions.from_args(argv)


def test_a_tcp_client_waits_for_its_server_and_reconnects_when_it_comes_back() -> None:
    """``tcpout://`` to an autopilot that is not up yet, then restarts (SITL does): the client's
    end tries again every second and hears the new server."""
    from vehicles.mavlink.streams import StreamLink

    address = ("127.0.0.1", free_port())
    client = StreamLink(7, 191, connect=address)  # nothing listens yet
    heard: list[str] = []

    def serve_one_heartbeat() -> None:
        server = StreamLink(1, 1, tcp=address)
        try:
            deadline = time.monotonic() + 10.0
            while not heard and time.monotonic() < deadline:
                server.receive_one(lambda m: None, 0.05)  # accepts the client
                server.send(mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3))
                server.flush()
                client.receive_one(lambda m: heard.append(m.get_type()), 0.05)
            assert heard == ["HEARTBEAT"], heard
        finally:
            server.close()

    try:
        assert not client.connected
        serve_one_heartbeat()
        heard.clear()
        serve_one_heartbeat()  # the first server is gone: the client noticed and reconnected
        assert client.stats.connects == 2
    finally:
        client.close()


def test_a_tap_sees_the_raw_mavlink_both_ways() -> None:
    """What a recording of the link gets (an agent of firmware publishes it): every frame queued
    for the far end, and every chunk read from it, byte for byte."""
    from vehicles.mavlink.streams import StreamLink

    address = ("127.0.0.1", free_port())
    server = StreamLink(1, 1, tcp=address)
    client = StreamLink(7, 191, connect=address)
    tapped: list[tuple[str, bytes]] = []
    client.tap = lambda direction, data: tapped.append((direction, data))
    try:
        heard: list[mavlink.MAVLink_message] = []

        deadline = time.monotonic() + 10.0
        while not heard and time.monotonic() < deadline:
            server.receive_one(lambda m: None, 0.05)
            server.send(mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3))
            server.flush()
            client.receive_one(heard.append, 0.05)
        client.send(mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3))
        client.flush()
        out = b"".join(d for k, d in tapped if k == "out")
        sent = [d for k, d in tapped if k == "in"]
        assert heard and out.startswith(heard[0].get_msgbuf()) and len(sent) == 1
        assert M.MAVLink(None).parse_char(sent[0]).get_type() == "HEARTBEAT"
    finally:
        client.close()
        server.close()


def test_what_a_client_flushed_is_in_flight_until_the_far_end_took_it_in() -> None:
    """``in_flight``: the bytes the far end's kernel has not acknowledged (an agent of firmware in
    lockstep waits for 0 before it lets its firmware run on). A peer that never reads still has
    them in its socket: 0 once they are there, not once they are read."""
    from vehicles.mavlink.streams import StreamLink

    with socket.create_server(("127.0.0.1", 0)) as listener:
        client = StreamLink(7, 191, connect=listener.getsockname()[:2])
        peer, _ = listener.accept()
        try:
            assert client.connected and client.in_flight() == 0
            for _ in range(20):
                client.send(mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3))
            client.flush()
            deadline = time.monotonic() + 10.0
            while client.in_flight() and time.monotonic() < deadline:
                time.sleep(0.001)
            assert client.in_flight() == 0
            assert len(peer.recv(65536)) == 20 * len(
                mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3).pack(M.MAVLink(None))
            )
        finally:
            client.close()
            peer.close()


def test_what_the_far_end_wrote_is_in_flight_here_until_it_all_arrived() -> None:
    """``peer_in_flight``: what the far end's socket holds unacknowledged toward this end (the
    agent of firmware in lockstep waits for 0 before it takes the firmware's stream of a tick).
    A far end that wrote more than this end's buffers take keeps the rest until this end reads."""
    from vehicles.mavlink.streams import StreamLink

    with socket.create_server(("127.0.0.1", 0)) as listener:
        client = StreamLink(7, 191, connect=listener.getsockname()[:2])
        peer, _ = listener.accept()
        try:
            assert client.connected and client.peer_in_flight() == 0
            peer.sendall(b"\xfd" * 1000)
            assert client.peer_in_flight() == 0  # acknowledged by this end's kernel: here, unread
            peer.setblocking(False)
            written = 1000
            try:
                while True:
                    written += peer.send(b"\xfd" * 65536)
            except BlockingIOError:
                pass
            assert client.peer_in_flight() > 0  # this end's buffers are full: the rest waits there
            read, stream = 0, client._streams[0]
            deadline = time.monotonic() + 10.0
            while read < written and time.monotonic() < deadline:
                if select.select([stream.fd], [], [], 0.1)[0]:
                    read += len(stream.read())
            assert read == written and client.peer_in_flight() == 0
        finally:
            client.close()
            peer.close()
