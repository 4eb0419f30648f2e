"""The vehicle's MAVLink behaviour in simulated time: commands, modes, rules, parameters.

Each test drives the real ``Vehicle`` through its parser and dispatch with a manual clock, so
minutes of flight take milliseconds. ``test_vehicle_process.py`` checks the same code as a
process on the wall clock.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from tests.sim import M, SimVehicle
from vehicles.autopilot.guidance import ardupilot_return_height, px4_return_height
from vehicles.autopilot.personas import Mode, persona
from vehicles.autopilot.settings import AutopilotSettings

PX4_OFFBOARD = 6 << 16
PX4_LOITER = (4 << 16) | (3 << 24)


def update_period(sim: SimVehicle) -> float:
    """Seconds between two autopilot updates: the resolution of every rule's timing."""
    return 1.0 / sim.vehicle.config.update_hz


def heartbeat(sim: SimVehicle) -> mavlink.MAVLink_message:
    sim.vehicle.link.send(sim.vehicle.telemetry.heartbeat())
    return sim.last("HEARTBEAT")


# ------------------------------------------------------------------------- identity
def test_px4_heartbeat_identity(px4: SimVehicle) -> None:
    hb = heartbeat(px4)
    assert hb.autopilot == M.MAV_AUTOPILOT_PX4 and hb.type == M.MAV_TYPE_QUADROTOR
    assert hb.custom_mode == PX4_LOITER
    assert hb.system_status == M.MAV_STATE_BOOT  # estimator not ready yet
    px4.run(1.5)
    assert heartbeat(px4).system_status == M.MAV_STATE_STANDBY


def test_ardupilot_heartbeat_identity(ardupilot: SimVehicle) -> None:
    hb = heartbeat(ardupilot)
    assert hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA and hb.custom_mode == 5  # LOITER


def test_streams_the_telemetry_set_at_default_rates(px4: SimVehicle) -> None:
    px4.run(10.0)
    counts: dict[str, int] = {}
    for m in px4.sent:
        counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
    expected = {
        "HEARTBEAT": 10,
        "SYS_STATUS": 10,
        "EXTENDED_SYS_STATE": 10,
        "GLOBAL_POSITION_INT": 100,
        "LOCAL_POSITION_NED": 100,
        "ATTITUDE": 100,
        "GPS_RAW_INT": 10,
        "BATTERY_STATUS": 5,
        "VFR_HUD": 20,
        "SYSTEM_TIME": 5,
        "POSITION_TARGET_LOCAL_NED": 20,
    }
    for name, n in expected.items():
        assert abs(counts.get(name, 0) - n) <= 1, (name, counts.get(name))
    assert 3 <= counts["HOME_POSITION"] <= 5  # from when the estimator is ready


def test_time_boot_ms_is_simulated_time(px4: SimVehicle) -> None:
    px4.run(3.0)
    assert px4.last("ATTITUDE").time_boot_ms == pytest.approx(3000, abs=120)


# ------------------------------------------------------------------------- arming
def test_arming_is_refused_until_the_estimator_is_ready(px4: SimVehicle) -> None:
    assert px4.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_TEMPORARILY_REJECTED  # as PX4 v1.16
    assert "Arming denied: no position estimate" in px4.texts()
    assert px4.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196) == M.MAV_RESULT_ACCEPTED  # forced
    assert px4.ap.armed


def test_prearm_bit_in_sys_status(px4: SimVehicle) -> None:
    px4.run(0.5)
    assert not px4.last("SYS_STATUS").onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK
    px4.run(1.5)
    assert px4.last("SYS_STATUS").onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK


def test_too_heavy_payload_refuses_to_arm() -> None:
    sim = SimVehicle("px4", payload_kg=1.4)
    sim.run(1.5)
    assert sim.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert "Arming denied: too heavy to fly" in sim.texts()
    sim.close()


def test_disarm_in_air_needs_force_and_then_it_falls(px4: SimVehicle) -> None:
    px4.take_off()
    assert px4.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == M.MAV_RESULT_DENIED
    assert px4.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196) == M.MAV_RESULT_ACCEPTED
    px4.run(3.0)
    assert px4.ap.on_ground


def test_auto_disarm_when_no_takeoff(px4: SimVehicle) -> None:
    px4.run(1.5)
    px4.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    waited = px4.run_until(lambda: not px4.ap.armed, 15)
    assert waited == pytest.approx(10.0, abs=update_period(px4) + 1e-9)
    assert "Disarmed: no takeoff" in px4.texts()


# ------------------------------------------------------------------------- takeoff, land
def test_px4_takeoff_default_height_then_loiter(px4: SimVehicle) -> None:
    px4.take_off()
    px4.run(3.0)
    assert -px4.ap.position[2] == pytest.approx(2.5, abs=0.05)
    assert px4.ap.mode is Mode.HOLD and heartbeat(px4).custom_mode == PX4_LOITER


def test_px4_takeoff_param7_is_amsl(px4: SimVehicle) -> None:
    px4.take_off(px4.vehicle.config.home.alt_m + 6.0)
    px4.run(3.0)
    assert -px4.ap.position[2] == pytest.approx(6.0, abs=0.05)


@pytest.mark.parametrize(("above_home_m", "climbs_to_m", "said"), [(1.0, 2.5, True), (2.45, 2.5, False)])
def test_px4_raises_a_takeoff_below_its_minimum_as_px4_does(
    px4: SimVehicle, above_home_m: float, climbs_to_m: float, said: bool
) -> None:
    """MAVProxy's ``takeoff 10`` sends 10 m AMSL, far below home: PX4 climbs to home +
    MIS_TAKEOFF_ALT and says so (not "bad altitude"); within 10 cm it says nothing."""
    px4.take_off(px4.vehicle.config.home.alt_m + above_home_m)
    px4.run(3.0)
    assert -px4.ap.position[2] == pytest.approx(climbs_to_m, abs=0.05)
    assert ("Using minimum takeoff altitude: 2.50 m" in px4.texts()) is said


def test_px4_mavproxy_takeoff_10_is_not_refused(px4: SimVehicle) -> None:
    px4.take_off(10.0)  # AMSL, 478 m below home
    px4.run(3.0)
    assert -px4.ap.position[2] == pytest.approx(2.5, abs=0.05)


def test_takeoff_while_disarmed_is_denied(px4: SimVehicle) -> None:
    px4.run(1.5)
    assert px4.command(M.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 7)) == M.MAV_RESULT_DENIED


def test_land_disarms_after_touchdown(px4: SimVehicle) -> None:
    px4.take_off()
    assert px4.command(M.MAV_CMD_NAV_LAND) == M.MAV_RESULT_ACCEPTED
    assert px4.ap.landed_state == M.MAV_LANDED_STATE_LANDING
    px4.run_until(lambda: px4.ap.on_ground, 10)
    waited = px4.run_until(lambda: not px4.ap.armed, 5)
    assert waited == pytest.approx(2.0, abs=update_period(px4) + 1e-9)  # COM_DISARM_LAND
    assert px4.ap.landed_state == M.MAV_LANDED_STATE_ON_GROUND
    assert "Landing detected, disarmed" in px4.texts()


def test_return_to_launch(px4: SimVehicle) -> None:
    """At RTL_RETURN_ALT (PX4's default is 60 m; 10 m here), then down at MPC_Z_V_AUTO_DN and,
    below MPC_LAND_ALT2, at MPC_LAND_SPEED."""
    px4.deliver(px4.client.param_set_encode(1, 1, b"RTL_RETURN_ALT", 10.0, M.MAV_PARAM_TYPE_REAL32))
    px4.take_off()
    px4.ap.reposition(np.array([15.0, -5.0, -4.0]))
    px4.run(15.0)
    assert px4.ap.position[0] == pytest.approx(15.0, abs=0.2)
    assert px4.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH) == M.MAV_RESULT_ACCEPTED
    heights, descents = [], []

    def track() -> bool:
        heights.append(-px4.ap.position[2])
        descents.append((heights[-1], px4.ap.model.velocity_ned[2]))
        return not px4.ap.armed

    px4.run_until(track, 60)
    assert np.hypot(*px4.ap.position[:2]) < 0.6
    assert 9.5 < max(heights) < 10.5
    assert max(v for h, v in descents if h < 4.0) == pytest.approx(0.7, abs=0.05)  # MPC_LAND_SPEED


@pytest.mark.parametrize(
    ("distance", "height", "expected"),
    [
        (17.0, 2.5, 30.0),  # beyond RTL_MIN_DIST: RTL_RETURN_ALT
        (5.6, 0.0, 5.6),  # within it: the 45 deg cone
        (3.0, 0.0, 4.0),  # never below 2 NAV_ACC_RAD outside the acceptance radius
        (1.0, 0.0, 2.0),  # inside it: twice the distance
        (1.0, 3.0, 3.0),  # and never a descent
        (50.0, 40.0, 40.0),  # above RTL_RETURN_ALT: where it is
    ],
)
def test_px4s_return_height_follows_its_cone(distance: float, height: float, expected: float) -> None:
    """PX4 v1.16.2's ``calculate_return_alt_from_cone_half_angle`` (RTL_CONE_ANG 45, RTL_MIN_DIST
    10, NAV_ACC_RAD 2, RTL_RETURN_ALT 30): its SITL returned from 5.6 m away at 5.2 m."""
    assert px4_return_height(distance, height, AutopilotSettings()) == pytest.approx(expected, abs=1e-9)


@pytest.mark.parametrize(
    ("distance", "height", "expected"),
    [(100.0, 5.0, 15.0), (2.0, 1.0, 6.0), (0.1, 1.0, 1.0), (0.0, 0.0, 0.3), (100.0, 40.0, 40.0)],
)
def test_arducopters_return_height_follows_its_cone(distance: float, height: float, expected: float) -> None:
    """ArduCopter 4.7's ``compute_return_target`` (RTL_ALT 15 m, RTL_CONE_SLOPE 3)."""
    settings = persona("ardupilot").default_settings()
    assert ardupilot_return_height(distance, height, settings) == pytest.approx(expected, abs=1e-9)


def test_home_is_where_the_vehicle_is_armed(px4: SimVehicle) -> None:
    """Both firmwares set home at arming: after a landing 20 m north, the next flight's return
    goes there, and HOME_POSITION says so (PX4 v1.16.2 SITL: tests/conformance, "setpoints")."""
    px4.take_off()
    px4.ap.reposition(np.array([20.0, 0.0, -4.0]))
    px4.run(12.0)
    assert px4.command(M.MAV_CMD_NAV_LAND) == M.MAV_RESULT_ACCEPTED
    px4.run_until(lambda: not px4.ap.armed, 30)
    assert px4.ap.home_ne == (0.0, 0.0)
    px4.take_off()
    assert px4.ap.home_ne[0] == pytest.approx(20.0, abs=0.3)
    px4.ap.reposition(np.array([25.0, 5.0, -4.0]))
    px4.run(8.0)
    assert px4.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH) == M.MAV_RESULT_ACCEPTED
    px4.run_until(lambda: not px4.ap.armed, 60)
    assert np.hypot(px4.ap.position[0] - px4.ap.home_ne[0], px4.ap.position[1] - px4.ap.home_ne[1]) < 0.6
    px4.run(2.5)
    home = px4.last("HOME_POSITION")
    assert (home.x, home.y) == pytest.approx(px4.ap.home_ne)
    assert home.latitude > px4.vehicle.config.home.lat_deg * 1e7 + 1000  # 20 m north is ~1,800e-7 deg


def test_reposition_goes_to_a_global_point(px4: SimVehicle) -> None:
    px4.take_off()
    home = px4.vehicle.config.home
    lat, lon, _ = home.to_global(20.0, 10.0, 0.0)
    px4.deliver(
        px4.client.command_int_encode(
            1,
            1,
            M.MAV_FRAME_GLOBAL,
            M.MAV_CMD_DO_REPOSITION,
            0,
            0,
            -1,
            0,
            0,
            math.nan,
            int(lat * 1e7),
            int(lon * 1e7),
            home.alt_m + 5.0,
        )
    )
    assert px4.last("COMMAND_ACK").result == M.MAV_RESULT_ACCEPTED
    px4.run(20.0)
    np.testing.assert_allclose(px4.ap.position, [20.0, 10.0, -5.0], atol=0.1)
    px4.deliver(
        px4.client.command_int_encode(
            1, 1, M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_DO_REPOSITION, 0, 0, -1, 0, 0, math.nan, 5, 5, -5.0
        )
    )
    assert px4.last("COMMAND_ACK").result == M.MAV_RESULT_UNSUPPORTED  # a local frame is not a reposition's


# ------------------------------------------------------------------------- PX4 offboard
def test_offboard_needs_a_setpoint_stream(px4: SimVehicle) -> None:
    px4.take_off()
    assert px4.set_mode(6) == M.MAV_RESULT_DENIED
    assert "Switching to OFFBOARD denied: no setpoints" in px4.texts()
    px4.velocity(0, 0, 0)
    assert px4.set_mode(6) == M.MAV_RESULT_ACCEPTED
    assert heartbeat(px4).custom_mode == PX4_OFFBOARD


def test_offboard_velocity_flies_ten_metres_north(px4: SimVehicle) -> None:
    px4.enter_offboard()
    start = px4.ap.position.copy()
    px4.stream(5.0, 2.0, mask=2503)
    px4.stream(2.0, 0.0, mask=2503)
    moved = px4.ap.position - start
    assert moved[0] == pytest.approx(10.0, abs=0.6)
    assert abs(moved[1]) < 0.05 and abs(moved[2]) < 0.05


def test_offboard_loss_falls_back_to_position_mode_and_says_so(px4: SimVehicle) -> None:
    px4.enter_offboard(1.0)
    px4.run(0.5)
    assert px4.ap.mode is Mode.OFFBOARD
    waited = px4.run_until(lambda: px4.ap.mode is Mode.NO_PILOT_POSCTL, 5)
    assert 0.5 < waited <= 0.5 + update_period(px4) + 1e-9  # COM_OF_LOSS_T = 1 s after it, to one update
    assert "Failsafe: offboard signal lost, position mode" in px4.texts()
    px4.run(3.0)
    assert abs(px4.vehicle.model.velocity_ned[0]) < 0.05  # level, where it was, and coming down


def test_offboard_loss_time_is_a_parameter(px4: SimVehicle) -> None:
    px4.deliver(px4.client.param_set_encode(1, 1, b"COM_OF_LOSS_T", 3.0, M.MAV_PARAM_TYPE_REAL32))
    px4.enter_offboard()
    waited = px4.run_until(lambda: px4.ap.mode is not Mode.OFFBOARD, 5)
    assert 3.0 < waited <= 3.0 + update_period(px4) + 1e-9


def test_body_frame_velocity_follows_the_heading(px4: SimVehicle) -> None:
    px4.enter_offboard()
    px4.stream(4.0, 0.0, mask=2503, yaw=math.pi / 2)  # turn east
    start = px4.ap.position.copy()
    px4.stream(3.0, 1.0, frame=M.MAV_FRAME_BODY_NED, mask=1479)
    moved = px4.ap.position - start
    assert moved[1] > 2.0 and abs(moved[0]) < 0.2


def test_position_setpoint(px4: SimVehicle) -> None:
    px4.take_off()
    for _ in range(300):
        px4.deliver(
            px4.client.set_position_target_local_ned_encode(
                0, 1, 1, M.MAV_FRAME_LOCAL_NED, 3576, 5.0, -3.0, -4.0, 0, 0, 0, 0, 0, 0, 0, 0
            )
        )
        if px4.ap.mode is not Mode.OFFBOARD:
            px4.set_mode(6)
        px4.run(0.05)
    np.testing.assert_allclose(px4.ap.position, [5.0, -3.0, -4.0], atol=0.05)


# ------------------------------------------------------------------------- ArduPilot guided
def test_ardupilot_takeoff_needs_guided(ardupilot: SimVehicle) -> None:
    """ArduCopter answers a refused NAV_TAKEOFF with FAILED (its do_user_takeoff said no)."""
    ardupilot.run(1.5)
    ardupilot.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ardupilot.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0) == M.MAV_RESULT_FAILED
    assert "Takeoff denied: not in GUIDED" in ardupilot.texts()


@pytest.mark.parametrize("param7", [math.nan, 0.0, -3.0])
def test_ardupilot_takeoff_must_go_up(ardupilot: SimVehicle, param7: float) -> None:
    ardupilot.run(1.5)
    ardupilot.set_mode(4)
    ardupilot.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ardupilot.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, param7) == M.MAV_RESULT_FAILED
    assert "Takeoff failed: altitude not above the vehicle" in ardupilot.texts()


def test_ardupilot_guided_flight(ardupilot: SimVehicle) -> None:
    sim = ardupilot
    sim.run(1.5)
    assert sim.set_mode(4) == M.MAV_RESULT_ACCEPTED
    assert sim.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert sim.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0) == M.MAV_RESULT_ACCEPTED  # relative
    sim.velocity(3.0, 0, 0)
    assert "setpoint ignored: takeoff in progress" in sim.texts()
    sim.run_until(lambda: sim.ap.landed_state == M.MAV_LANDED_STATE_IN_AIR, 20)
    assert -sim.ap.position[2] == pytest.approx(5.0, abs=0.15)
    assert heartbeat(sim).custom_mode == 4
    start = sim.ap.position.copy()
    for _ in range(10):  # 2 m/s for 10 s at 1 Hz: "re-sent at least every second"
        sim.velocity(2.0, 0, 0)
        sim.run(1.0)
    assert sim.ap.position[0] - start[0] == pytest.approx(19.0, abs=1.5)
    sim.run(1.5)
    assert sim.vehicle.model.velocity_ned[0] > 1.9  # still going 2.5 s after the last one
    sim.run(3.0)
    assert abs(sim.vehicle.model.velocity_ned[0]) < 0.1  # stopped after 3 s
    assert sim.set_mode(9) == M.MAV_RESULT_ACCEPTED
    sim.run_until(lambda: not sim.ap.armed, 20)


def test_ardupilot_ignores_setpoints_outside_guided(ardupilot: SimVehicle) -> None:
    ardupilot.run(1.5)
    ardupilot.velocity(1.0, 0, 0)
    assert ardupilot.ap.setpoint is None and ardupilot.ap.setpoints_ignored == 1
    assert not [t for t in ardupilot.texts() if "setpoint" in t]  # without a word, as ArduCopter


def test_ardupilot_set_mode_message(ardupilot: SimVehicle) -> None:
    ardupilot.deliver(ardupilot.client.set_mode_encode(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4))
    assert ardupilot.ap.mode is Mode.OFFBOARD
    assert ardupilot.last("COMMAND_ACK").command == M.MAVLINK_MSG_ID_SET_MODE


def test_ardupilot_offset_frames(ardupilot: SimVehicle) -> None:
    sim = ardupilot
    sim.run(1.5)
    sim.set_mode(4)
    sim.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    sim.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0)
    sim.run_until(lambda: sim.ap.landed_state == M.MAV_LANDED_STATE_IN_AIR, 20)
    here = sim.ap.position.copy()
    sim.deliver(
        sim.client.set_position_target_local_ned_encode(
            0, 1, 1, M.MAV_FRAME_LOCAL_OFFSET_NED, 3576, 4.0, 2.0, 0.0, 0, 0, 0, 0, 0, 0, 0, 0
        )
    )
    sim.run(12.0)
    np.testing.assert_allclose(sim.ap.position, here + [4.0, 2.0, 0.0], atol=0.1)


# ------------------------------------------------------------------------- commands
def test_unknown_command_is_unsupported(px4: SimVehicle) -> None:
    assert px4.command(M.MAV_CMD_DO_SET_SERVO, 1, 1500) == M.MAV_RESULT_UNSUPPORTED


def test_unsupported_mode_is_refused(px4: SimVehicle) -> None:
    assert px4.set_mode(3) == M.MAV_RESULT_UNSUPPORTED  # POSCTL needs an RC
    assert px4.command(M.MAV_CMD_DO_SET_MODE, 0, 0, 0) == M.MAV_RESULT_UNSUPPORTED


def test_commands_for_another_system_are_ignored(px4: SimVehicle) -> None:
    px4.sent.clear()
    px4.deliver(px4.client.command_long_encode(7, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 21196, 0, 0, 0, 0, 0))
    assert not px4.sent and not px4.ap.armed


def test_broadcast_commands_are_answered(px4: SimVehicle) -> None:
    assert px4.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, target=0) == M.MAV_RESULT_ACCEPTED


def test_request_message_sends_after_the_ack(px4: SimVehicle) -> None:
    assert px4.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == M.MAV_RESULT_ACCEPTED
    types = [m.get_type() for m in px4.sent]
    assert types == ["COMMAND_ACK", "AUTOPILOT_VERSION"]
    version = px4.sent[1]
    assert version.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert version.capabilities & M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    assert (
        px4.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION) == M.MAV_RESULT_TEMPORARILY_REJECTED
    )  # no home before the estimator
    assert px4.command(M.MAV_CMD_REQUEST_MESSAGE, 9999) == M.MAV_RESULT_DENIED  # as PX4 v1.16 (tests/conformance)


def test_get_home_position_is_answered_as_request_message_is(px4: SimVehicle) -> None:
    """MAV_CMD_GET_HOME_POSITION (410), deprecated but what MAVProxy sends."""
    px4.run(1.5)  # estimator ready: a home to report
    px4.sent.clear()
    assert px4.command(M.MAV_CMD_GET_HOME_POSITION) == M.MAV_RESULT_ACCEPTED
    assert "HOME_POSITION" in [m.get_type() for m in px4.sent]


def test_sys_status_reports_no_fence_breach(px4: SimVehicle) -> None:
    """The geofence health bit is set while the fence is neither present nor breached, as
    ArduPilot sets it: MAVProxy announces "fence breach" when that bit is clear."""
    status = px4.vehicle.telemetry.sys_status()
    assert status.onboard_control_sensors_health & M.MAV_SYS_STATUS_GEOFENCE
    assert not status.onboard_control_sensors_present & M.MAV_SYS_STATUS_GEOFENCE


def test_set_message_interval_changes_rates(px4: SimVehicle) -> None:
    att = M.MAVLINK_MSG_ID_ATTITUDE
    assert px4.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, att, 40_000) == M.MAV_RESULT_ACCEPTED  # 25 Hz
    assert px4.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_GPS_RAW_INT, -1) == M.MAV_RESULT_ACCEPTED
    assert (
        px4.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 100_000)
        == M.MAV_RESULT_ACCEPTED
    )
    px4.sent.clear()
    px4.run(4.0)
    count = {
        t: sum(m.get_type() == t for m in px4.sent)
        for t in ("ATTITUDE", "GPS_RAW_INT", "ATTITUDE_QUATERNION", "HEARTBEAT")
    }
    assert abs(count["HEARTBEAT"] - 4) <= 1  # untouched
    assert count["GPS_RAW_INT"] == 0
    assert abs(count["ATTITUDE"] - 100) <= 1 and abs(count["ATTITUDE_QUATERNION"] - 40) <= 1
    assert px4.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, att) == M.MAV_RESULT_ACCEPTED
    assert px4.last("MESSAGE_INTERVAL").interval_us == 40_000
    assert px4.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, att, 0) == M.MAV_RESULT_ACCEPTED  # back to default
    assert px4.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, att) == M.MAV_RESULT_ACCEPTED
    assert px4.last("MESSAGE_INTERVAL").interval_us == 100_000
    assert px4.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 12345, 1000) == M.MAV_RESULT_UNSUPPORTED


# ------------------------------------------------------------------------- parameters, missions, time
def test_parameter_list_is_consistent(px4: SimVehicle) -> None:
    px4.sent.clear()
    px4.deliver(px4.client.param_request_list_encode(1, 1))
    px4.run(1.0)  # a paced stream, PARAMS_PER_BURST at a time
    values = [m for m in px4.sent if m.get_type() == "PARAM_VALUE"]
    assert len(values) == values[0].param_count
    assert sorted(v.param_index for v in values) == list(range(len(values)))
    names = {v.param_id for v in values}
    assert {"SIM_PAYLOAD_KG", "SIM_ATT_TAU", "MIS_TAKEOFF_ALT", "COM_OF_LOSS_T", "SIM_TILT_P"} <= names


def test_parameter_read_by_name_and_index(px4: SimVehicle) -> None:
    px4.deliver(px4.client.param_request_read_encode(1, 1, b"SIM_ATT_TAU", -1))
    value = px4.last("PARAM_VALUE")
    assert value.param_id == "SIM_ATT_TAU" and value.param_value == pytest.approx(0.018)
    px4.deliver(px4.client.param_request_read_encode(1, 1, b"", value.param_index))
    assert px4.last("PARAM_VALUE").param_id == "SIM_ATT_TAU"


def test_param_set_payload_changes_the_live_model(px4: SimVehicle) -> None:
    px4.deliver(px4.client.param_set_encode(1, 1, b"SIM_PAYLOAD_KG", 0.42, M.MAV_PARAM_TYPE_REAL32))
    assert px4.last("PARAM_VALUE").param_value == pytest.approx(0.42)
    assert px4.vehicle.model.mass_ratio == pytest.approx(1.3)


def test_param_set_refusals_echo_the_value_in_force(px4: SimVehicle) -> None:
    px4.deliver(px4.client.param_set_encode(1, 1, b"SIM_ATT_TAU", 0.5, M.MAV_PARAM_TYPE_REAL32))
    assert px4.last("PARAM_VALUE").param_value == pytest.approx(0.018)
    assert "SIM_ATT_TAU is read-only" in px4.texts()
    px4.deliver(px4.client.param_set_encode(1, 1, b"MPC_XY_VEL_MAX", math.nan, M.MAV_PARAM_TYPE_REAL32))
    assert px4.last("PARAM_VALUE").param_value == pytest.approx(12.0)
    px4.sent.clear()
    px4.deliver(px4.client.param_set_encode(1, 1, b"NO_SUCH_PARAM", 1.0, M.MAV_PARAM_TYPE_REAL32))
    assert not any(m.get_type() == "PARAM_VALUE" for m in px4.sent)


def test_param_set_limit_applies(px4: SimVehicle) -> None:
    px4.deliver(px4.client.param_set_encode(1, 1, b"MPC_XY_VEL_MAX", 3.0, M.MAV_PARAM_TYPE_REAL32))
    px4.enter_offboard(10.0)
    px4.stream(5.0, 10.0)
    assert px4.vehicle.model.velocity_ned[0] == pytest.approx(3.0, abs=0.05)


@pytest.mark.parametrize(
    "mission_type", [M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY]
)
def test_mission_list_is_empty(px4: SimVehicle, mission_type: int) -> None:
    px4.deliver(px4.client.mission_request_list_encode(1, 1, mission_type))
    count = px4.last("MISSION_COUNT")
    assert count.count == 0 and count.mission_type == mission_type and count.target_system == 255


def test_timesync_reply(px4: SimVehicle) -> None:
    px4.run(2.0)
    px4.deliver(px4.client.timesync_encode(0, 123456789))
    reply = px4.last("TIMESYNC")
    assert reply.ts1 == 123456789 and reply.tc1 == px4.ap.now_ns


def test_global_local_and_home_agree() -> None:
    sim = SimVehicle("px4")
    sim.take_off()
    sim.ap.reposition(np.array([30.0, -12.0, -8.0]))
    sim.run(25.0)
    home, gpos, lpos = sim.last("HOME_POSITION"), sim.last("GLOBAL_POSITION_INT"), sim.last("LOCAL_POSITION_NED")
    h = sim.vehicle.config.home
    assert (home.latitude, home.longitude, home.altitude) == (
        round(h.lat_deg * 1e7),
        round(h.lon_deg * 1e7),
        round(h.alt_m * 1000),
    )
    north, east, down = h.to_local(gpos.lat * 1e-7, gpos.lon * 1e-7, gpos.alt * 1e-3)
    assert (north, east, down) == pytest.approx((lpos.x, lpos.y, lpos.z), abs=0.02)
    assert gpos.relative_alt == pytest.approx(-lpos.z * 1000, abs=2)
    assert (lpos.x, lpos.y, lpos.z) == pytest.approx((30.0, -12.0, -8.0), abs=0.1)
    sim.close()


def test_home_is_configurable() -> None:
    from contracts.geo import Home

    sim = SimVehicle("px4", home=Home(-35.363261, 149.165230, 584.0))
    sim.run(2.5)
    assert sim.last("GLOBAL_POSITION_INT").lat == round(-35.363261 * 1e7)
    assert sim.last("HOME_POSITION").altitude == 584000
    sim.close()


# ------------------------------------------------------------------------- bad setpoints
@pytest.mark.parametrize(
    "kwargs, text",
    [
        ({"vn": math.nan}, "setpoint with NaN/inf ignored"),
        ({"vn": math.inf}, "setpoint with NaN/inf ignored"),
        ({"vn": 1e9}, "setpoint out of range ignored"),
        ({"frame": M.MAV_FRAME_GLOBAL_INT}, "setpoint frame 5 unsupported"),
        ({"mask": 3527 & ~64}, "setpoint type_mask 3463: accel/force unsupported"),
        ({"mask": 3527 | 8}, "setpoint type_mask 3535 unsupported"),
        ({"mask": 0xFFF}, "setpoint type_mask 4095 unsupported"),
        ({"mask": (3527 & ~64) | 512}, "setpoint type_mask 3975: accel/force unsupported"),
    ],
)
def test_bad_setpoints_are_refused_and_announced(px4: SimVehicle, kwargs: dict, text: str) -> None:
    px4.enter_offboard()
    before = px4.ap.setpoint
    args = {"vn": 1.0, "ve": 0.0, "vd": 0.0} | kwargs
    px4.velocity(**args)
    assert px4.ap.setpoint is before
    px4.run(0.05)
    assert text in px4.texts()


@pytest.mark.parametrize("persona", ["px4", "ardupilot"])
def test_the_force_bit_with_accelerations_ignored_is_flown(persona: str) -> None:
    """PX4 v1.16 (``mavlink_receiver``) and ArduCopter (``GCS_MAVLink_Copter``) refuse FORCE_SET only
    when an acceleration is used: a position-only mask of 0x0FF8 flies. Found by flying
    bench/px4_step_response.py's dialogue against PX4 SITL and the persona."""
    sim = SimVehicle(persona)
    if persona == "px4":
        sim.enter_offboard()
    else:
        sim.run(1.5)
        assert sim.set_mode(4) == M.MAV_RESULT_ACCEPTED  # GUIDED
        sim.take_off(5.0)
    sim.velocity(1.0, 0.0, 0.0, mask=3527 | 512)
    sim.run(0.05)
    assert sim.ap.setpoint is not None and sim.ap.setpoint.velocity == (1.0, 0.0, 0.0)
    assert not [t for t in sim.texts() if "unsupported" in t]
    sim.close()


def test_px4_refuses_ardupilot_only_frames(px4: SimVehicle) -> None:
    px4.velocity(1.0, 0, 0, frame=M.MAV_FRAME_LOCAL_OFFSET_NED)
    px4.run(0.05)
    assert "setpoint frame 7 unsupported" in px4.texts()


def test_huge_but_finite_speed_is_limited(px4: SimVehicle) -> None:
    px4.enter_offboard(500.0)
    px4.stream(8.0, 500.0)
    assert px4.vehicle.model.velocity_ned[0] == pytest.approx(12.0, abs=0.2)


def test_a_flood_of_bad_setpoints_stays_quiet(px4: SimVehicle) -> None:
    px4.run(1.5)
    for _ in range(5000):
        px4.velocity(math.nan, 0, 0)
    px4.run(0.1)
    assert px4.texts().count("setpoint with NaN/inf ignored") == 1


def test_wind_pushes_a_hovering_vehicle_and_hold_brings_it_back() -> None:
    from vehicles.dynamics.model_params import Disturbances

    sim = SimVehicle("px4", disturbances=Disturbances(wind_ned=(3.0, 0.0, 0.0), gust_std=0.5, seed=4))
    sim.take_off()
    sim.run(20.0)
    assert abs(sim.ap.position[0]) < 0.3  # the position hold holds against the wind
    tilt_forward = -sim.vehicle.model.attitude[1]
    assert tilt_forward < -0.01  # leaning into a wind from the south
    sim.close()
