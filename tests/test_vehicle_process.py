"""The vehicle as a real process on the wall clock, talked to over UDP with pymavlink."""

from __future__ import annotations

import math
import os
import select
import signal
import subprocess
import sys
import time

import pytest

from harness.ground.gcs import GroundStation, M, free_udp_port, vehicle_process
from vehicles.mavlink.link import MavlinkLink
from vehicles.vehicle import VehicleConfig


def test_default_ports_follow_px4_sitl() -> None:
    cfg = VehicleConfig(id=3)
    assert cfg.system_id == 4
    assert cfg.bind == ("127.0.0.1", 14583)  # loopback unless asked (--bind 0.0.0.0:PORT)
    assert cfg.target == ("127.0.0.1", 14543)


def test_bad_config_is_refused_before_anything_starts() -> None:
    for bad in (["--id", "400"], ["--persona", "betaflight"], ["--payload", "-1"], ["--home", "95,0,0"]):
        proc = subprocess.run([sys.executable, "-m", "vehicles", *bad], capture_output=True, text=True, timeout=60)
        assert proc.returncode == 2, (bad, proc.stderr)


def test_a_truncated_frame_does_not_swallow_the_next_datagram() -> None:
    with MavlinkLink(1, 1, ("127.0.0.1", 0), ("127.0.0.1", 9)) as link:
        sender = GroundStation(free_udp_port(), link.address[1])
        try:
            ping = sender.mav.ping_encode(7, 1, 0, 0)
            frame = ping.pack(sender.mav)
            sender.send_raw(frame[:9])  # a header that promises more bytes than come
            sender.send_raw(frame)
            got: list = []
            deadline = time.monotonic() + 5
            while not got and time.monotonic() < deadline:
                select.select([link.socket], [], [], 0.1)
                link.receive(got.append)
            assert [m.get_type() for m in got] == ["PING"] and got[0].time_usec == 7
        finally:
            sender.close()


def test_heartbeat_identity_and_mavlink2_framing() -> None:
    with vehicle_process(vehicle_id=3) as (_, gcs):
        hb = gcs.wait("HEARTBEAT")
        assert hb.get_srcSystem() == 4 and hb.get_srcComponent() == M.MAV_COMP_ID_AUTOPILOT1
        assert hb.autopilot == M.MAV_AUTOPILOT_PX4 and hb.type == M.MAV_TYPE_QUADROTOR
        assert hb.get_msgbuf()[0] == 0xFD  # MAVLink 2 start byte


def test_answers_whoever_talks_to_it() -> None:
    with vehicle_process() as (_, gcs):
        other = GroundStation(free_udp_port(), gcs.vehicle[1], system_id=254)
        try:
            other.send(other.mav.param_request_read_encode(1, 1, b"SIM_MASS_KG", -1))
            value = other.wait("PARAM_VALUE", 5, lambda m: m.param_id == "SIM_MASS_KG")
            assert value.param_value == pytest.approx(1.4)
            other.wait("HEARTBEAT", 5)  # and it now streams to the new peer too
        finally:
            other.close()


def test_bad_bytes_are_survived_and_ignored() -> None:
    with vehicle_process() as (proc, gcs):
        gcs.wait("SYS_STATUS", 10, lambda m: m.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK)
        arm = gcs.mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        frame = bytearray(arm.pack(gcs.mav))
        frame[-1] ^= 0xFF  # wrong CRC
        gcs.send_raw(bytes(frame))
        gcs.send_raw(bytes(frame[:7]))  # truncated
        gcs.send_raw(os.urandom(300))  # garbage
        gcs.send_raw(b"\xfd" + bytes(40))  # a header of zeros
        unknown = bytearray(frame)
        unknown[7:10] = b"\xff\xff\x00"  # an id no dialect knows
        gcs.send_raw(bytes(unknown))
        assert gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == M.MAV_RESULT_ACCEPTED
        hb = gcs.wait("HEARTBEAT", 3)
        assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, "a corrupted ARM must not arm"
        assert proc.poll() is None


def test_a_flood_of_setpoints_does_not_stall_the_vehicle() -> None:
    with vehicle_process() as (proc, gcs):
        sp = gcs.mav.set_position_target_local_ned_encode(
            0, 1, 1, M.MAV_FRAME_LOCAL_NED, 3527, 0, 0, 0, math.nan, 0, 0, 0, 0, 0, 0, 0
        )
        for _ in range(20000):
            gcs.send(sp)
        # The kernel drops what overflows the socket buffer, so the command may be lost: resend.
        assert (
            gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, timeout=5.0, attempts=10)
            == M.MAV_RESULT_ACCEPTED
        )
        gcs.wait("HEARTBEAT", 3)
        texts = [t for t in gcs.statustexts() if t == "setpoint with NaN/inf ignored"]
        assert 1 <= len(texts) <= 5  # rate-limited
        assert proc.poll() is None


def test_the_process_runs_one_thread() -> None:
    """No BLAS thread pool per vehicle: fifty of them would spin on two cores."""
    with vehicle_process() as (proc, _):
        assert len(os.listdir(f"/proc/{proc.pid}/task")) == 1


def test_sigint_stops_the_process_cleanly() -> None:
    with vehicle_process() as (proc, gcs):
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=5) == 0


@pytest.mark.slow  # > 15 s; .ci/run runs it, plain pytest does not
def test_ardupilot_persona_flown_the_guided_way() -> None:
    """ArduPilot's "Copter Commands in Guided Mode": GUIDED, arm, takeoff (param7 = relative
    altitude), velocity with type_mask 3527, then LAND."""
    with vehicle_process("--persona", "ardupilot") as (_, gcs):
        hb = gcs.wait("HEARTBEAT")
        assert hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA
        gcs.wait("SYS_STATUS", 10, lambda m: m.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK)
        assert gcs.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4) == M.MAV_RESULT_ACCEPTED
        gcs.wait("HEARTBEAT", 3, lambda m: m.custom_mode == 4)
        assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
        assert gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 3.0) == M.MAV_RESULT_ACCEPTED
        gcs.wait("GLOBAL_POSITION_INT", 15, lambda m: m.relative_alt > 2900)
        gcs.wait("EXTENDED_SYS_STATE", 5, lambda m: m.landed_state == M.MAV_LANDED_STATE_IN_AIR)
        start = gcs.wait("LOCAL_POSITION_NED")
        sent = 0
        while sent < 30:  # 2 m/s north for 3 s at 10 Hz, paced by the vehicle's 10 Hz position stream
            gcs.wait("LOCAL_POSITION_NED", 2)
            gcs.velocity(2.0, 0.0, 0.0, mask=3527)
            sent += 1
        moving = gcs.wait("LOCAL_POSITION_NED", 2)
        assert moving.vx == pytest.approx(2.0, abs=0.1)
        stopped = gcs.wait("LOCAL_POSITION_NED", 8, lambda m: abs(m.vx) < 0.05)  # GUIDED stops after 3 s
        assert stopped.time_boot_ms - moving.time_boot_ms >= 2900
        assert stopped.x - start.x > 5.0
        assert gcs.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 9) == M.MAV_RESULT_ACCEPTED
        gcs.wait("HEARTBEAT", 20, lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
        assert gcs.wait("EXTENDED_SYS_STATE", 3).landed_state == M.MAV_LANDED_STATE_ON_GROUND
