"""The mission protocol and mission flight of each persona, message by message, in simulated time.

Items are encoded by pymavlink (MISSION_ITEM_INT, as QGroundControl and MAVProxy send them) and
go through the vehicle's real parser and handlers (``tests.sim``).
"""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from contracts.geo import Home
from tests.sim import SimVehicle
from vehicles.autopilot.flight import Reference
from vehicles.autopilot.missions import RETRY_S, TIMEOUT_S
from vehicles.autopilot.personas import Mode

M = mavlink
HOME = Home()
REL = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
MISSION, FENCE, RALLY = M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY


def item(
    command: int,
    north: float = 0.0,
    east: float = 0.0,
    alt: float = 0.0,
    p1: float = 0.0,
    p2: float = 0.0,
    frame: int = REL,
    here: bool = False,
) -> dict:
    """MISSION_ITEM_INT's fields for a point ``north``/``east`` of home (m), ``alt`` above home."""
    lat, lon, _ = HOME.to_global(north, east, 0.0)
    x, y = (0, 0) if here else (round(lat * 1e7), round(lon * 1e7))
    return dict(frame=frame, command=command, p=(p1, p2, 0.0, math.nan), x=x, y=y, z=alt)


def upload(sim: SimVehicle, items: list[dict], mission_type: int = MISSION, lose: int | None = None) -> int:
    """Upload as a ground station does: MISSION_COUNT, then each requested item; returns the ACK's
    result. ``lose``: the first time this item is asked for, the answer is lost."""
    sim.sent.clear()
    sim.deliver(sim.client.mission_count_encode(1, 1, len(items), mission_type))
    answered = 0
    while True:
        acks = [m for m in sim.sent if m.get_type() == "MISSION_ACK"]
        if acks:
            return acks[-1].type
        requests = [m for m in sim.sent if m.get_type() == "MISSION_REQUEST_INT"]
        assert len(requests) > answered, "the vehicle asked for nothing"
        answered = len(requests)
        seq = requests[-1].seq
        assert requests[-1].mission_type == mission_type and requests[-1].target_system == 255
        if seq == lose:
            lose = None
            sim.run(RETRY_S + 0.2)  # the vehicle asks again
            continue
        f = items[seq]
        sim.deliver(
            sim.client.mission_item_int_encode(
                1, 1, seq, f["frame"], f["command"], 0, 1, *f["p"], f["x"], f["y"], f["z"], mission_type
            )
        )


def download(sim: SimVehicle, mission_type: int = MISSION) -> list[mavlink.MAVLink_message]:
    sim.sent.clear()
    sim.deliver(sim.client.mission_request_list_encode(1, 1, mission_type))
    out = []
    for seq in range(sim.last("MISSION_COUNT").count):
        sim.deliver(sim.client.mission_request_int_encode(1, 1, seq, mission_type))
        out.append(sim.last("MISSION_ITEM_INT"))
    sim.deliver(sim.client.mission_ack_encode(1, 1, M.MAV_MISSION_ACCEPTED, mission_type))
    return out


def square(takeoff: bool = True, land: bool = True) -> list[dict]:
    """Takeoff to 5 m, two waypoints 20 m apart, land: the 2-waypoint mission of the issue."""
    items = [item(M.MAV_CMD_NAV_TAKEOFF, alt=5.0, here=True)] if takeoff else []
    items += [item(M.MAV_CMD_NAV_WAYPOINT, 20.0, 0.0, 5.0), item(M.MAV_CMD_NAV_WAYPOINT, 20.0, 20.0, 8.0)]
    return items + ([item(M.MAV_CMD_NAV_LAND, here=True)] if land else [])


def param(sim: SimVehicle, name: str, value: float, kind: int = M.MAV_PARAM_TYPE_REAL32) -> None:
    """PARAM_SET as QGroundControl sends it (PX4's INT32 bytewise), and check the echo."""
    bytewise = sim.ap.persona.name == "px4" and kind == M.MAV_PARAM_TYPE_INT32
    raw = struct.unpack("<f", struct.pack("<i", int(value)))[0] if bytewise else value
    sim.deliver(sim.client.param_set_encode(1, 1, name.encode(), raw, kind))
    echo = sim.last("PARAM_VALUE")
    got = struct.unpack("<i", struct.pack("<f", echo.param_value))[0] if bytewise else echo.param_value
    assert echo.param_id == name and got == pytest.approx(value), sim.texts()


# ---------------------------------------------------------------------------------------- protocol
def test_px4_download_returns_the_upload_as_sent(px4: SimVehicle) -> None:
    items = square()
    assert upload(px4, items) == M.MAV_MISSION_ACCEPTED
    got = download(px4)
    assert [(m.command, m.frame, m.x, m.y, m.z) for m in got] == [
        (f["command"], f["frame"], f["x"], f["y"], f["z"]) for f in items
    ]
    assert got[0].current == 1 and not any(m.current for m in got[1:])


def test_ardupilot_keeps_home_as_item_0(ardupilot: SimVehicle) -> None:
    """ArduPilot: whatever the upload's item 0, a download's item 0 is home (AMSL), as its SITL
    answers; and 'Flight plan received'."""
    items = [item(M.MAV_CMD_NAV_WAYPOINT, 5.0, 5.0, 1.0)] + square()
    assert upload(ardupilot, items) == M.MAV_MISSION_ACCEPTED
    assert "Flight plan received" in ardupilot.texts()
    got = download(ardupilot)
    assert len(got) == 5
    home = got[0]
    assert (home.frame, home.command, home.x, home.y) == (
        M.MAV_FRAME_GLOBAL,
        M.MAV_CMD_NAV_WAYPOINT,
        round(HOME.lat_deg * 1e7),
        round(HOME.lon_deg * 1e7),
    )
    assert home.z == pytest.approx(HOME.alt_m)
    assert [m.z for m in got[1:]] == [f["z"] for f in items[1:]]


def test_a_lost_item_is_asked_for_again(px4: SimVehicle) -> None:
    assert upload(px4, square(), lose=1) == M.MAV_MISSION_ACCEPTED
    assert len(download(px4)) == 4


def test_a_stalled_upload_is_cancelled(px4: SimVehicle) -> None:
    px4.sent.clear()
    px4.deliver(px4.client.mission_count_encode(1, 1, 3, MISSION))
    px4.run(TIMEOUT_S + 0.5)
    asked = [m.seq for m in px4.sent if m.get_type() == "MISSION_REQUEST_INT"]
    assert asked[0] == 0 and len(asked) >= 5 and set(asked) == {0}  # asked again every RETRY_S
    assert px4.last("MISSION_ACK").type == M.MAV_MISSION_OPERATION_CANCELLED
    assert "Mission upload timed out" in px4.texts()


@pytest.mark.parametrize(
    ("bad", "result"),
    [
        (dict(command=M.MAV_CMD_DO_SET_SERVO), M.MAV_MISSION_UNSUPPORTED),
        (dict(frame=M.MAV_FRAME_BODY_NED), M.MAV_MISSION_UNSUPPORTED_FRAME),
        (dict(x=91 * 10**7), M.MAV_MISSION_INVALID_PARAM5_X),
        (dict(z=math.nan), M.MAV_MISSION_INVALID_PARAM7),
        (dict(z=5000.0), M.MAV_MISSION_INVALID_PARAM7),
        (dict(p=(-1.0, 0.0, 0.0, 0.0)), M.MAV_MISSION_INVALID_PARAM1),
        (dict(p=(0.0, math.inf, 0.0, 0.0)), M.MAV_MISSION_INVALID_PARAM2),
    ],
)
def test_a_bad_item_is_refused_with_the_firmware_code(px4: SimVehicle, bad: dict, result: int) -> None:
    items = square()
    items[1] = {**items[1], **bad}
    assert upload(px4, items) == result
    assert download(px4) == []  # nothing stored


def test_far_items_and_long_lists_are_refused(px4: SimVehicle) -> None:
    """50 km is taken, as both firmwares take it; 2,000 km is not (``MAX_DISTANCE_M``)."""
    assert upload(px4, [item(M.MAV_CMD_NAV_WAYPOINT, 50_000.0, 0.0, 5.0)]) == M.MAV_MISSION_ACCEPTED
    assert upload(px4, [item(M.MAV_CMD_NAV_WAYPOINT, 2_000_000.0, 0.0, 5.0)]) == M.MAV_MISSION_INVALID_PARAM5_X
    px4.deliver(px4.client.mission_count_encode(1, 1, 501, MISSION))
    assert px4.last("MISSION_ACK").type == M.MAV_MISSION_NO_SPACE


def test_lists_that_do_not_hold_together_are_refused(px4: SimVehicle) -> None:
    jump = item(M.MAV_CMD_DO_JUMP, p1=9.0, p2=1.0, frame=M.MAV_FRAME_MISSION)
    assert upload(px4, square() + [jump]) == M.MAV_MISSION_INVALID
    vertex = item(M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, 50.0, 50.0, p1=4.0, frame=M.MAV_FRAME_GLOBAL_INT)
    assert upload(px4, [vertex] * 3, FENCE) == M.MAV_MISSION_INVALID  # 3 of its 4 vertices


def test_clear_all_clears_every_list(px4: SimVehicle) -> None:
    assert upload(px4, square()) == M.MAV_MISSION_ACCEPTED
    assert upload(px4, [item(M.MAV_CMD_NAV_RALLY_POINT, 30.0, 0.0, 10.0)], RALLY) == M.MAV_MISSION_ACCEPTED
    px4.deliver(px4.client.mission_clear_all_encode(1, 1, M.MAV_MISSION_TYPE_ALL))
    assert px4.last("MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
    assert download(px4) == [] and download(px4, RALLY) == []


def test_another_uploader_is_denied_while_one_uploads(px4: SimVehicle) -> None:
    px4.deliver(px4.client.mission_count_encode(1, 1, 3, MISSION))
    other = M.MAVLink(None, srcSystem=254, srcComponent=190)
    frame = other.mission_count_encode(1, 1, 2, MISSION).pack(other)
    for msg in px4._parser.parse_buffer(frame) or []:
        px4.vehicle.handle(msg)
    ack = px4.last("MISSION_ACK")
    assert ack.type == M.MAV_MISSION_DENIED and ack.target_system == 254


# ---------------------------------------------------------------------------------------- flight
def fly_px4_mission(
    px4: SimVehicle, items: list[dict], timeout_s: float = 120.0, texts: list[str] | None = None
) -> list[int]:
    """Upload, switch to AUTO.MISSION, arm; PX4 takes off and flies it. Returns the items reached
    (and adds what the vehicle said to ``texts``)."""
    assert upload(px4, items) == M.MAV_MISSION_ACCEPTED
    px4.run(1.5)
    assert px4.set_mode(4, 4) == M.MAV_RESULT_ACCEPTED
    px4.sent.clear()
    assert px4.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    reached: list[int] = []

    def done() -> bool:
        reached.extend(m.seq for m in px4.sent if m.get_type() == "MISSION_ITEM_REACHED")
        if texts is not None:
            texts.extend(px4.texts())
        px4.sent.clear()
        return not px4.ap.armed

    px4.run_until(done, timeout_s)
    return reached


def test_px4_flies_takeoff_two_waypoints_and_land(px4: SimVehicle) -> None:
    path: list[np.ndarray] = []
    items = square()
    original = px4.ap.update

    def tracked(now_ns: int) -> Reference:
        path.append(px4.ap.position.copy())
        return original(now_ns)

    px4.ap.update = tracked  # type: ignore[method-assign]
    texts: list[str] = []
    reached = fly_px4_mission(px4, items, texts=texts)
    assert reached == [0, 1, 2, 3]
    trail = np.array(path)
    assert trail[:, 2].min() == pytest.approx(-8.0, abs=0.9)  # the second waypoint's 8 m
    for north, east in ((20.0, 0.0), (20.0, 20.0)):  # each passed within NAV_ACC_RAD (10 m)
        assert np.hypot(trail[:, 0] - north, trail[:, 1] - east).min() <= 10.0 + 0.5
    assert "Landing detected, disarmed" in texts


def test_mission_current_follows_the_flight(px4: SimVehicle) -> None:
    assert upload(px4, square()) == M.MAV_MISSION_ACCEPTED
    px4.run(1.5)
    px4.set_mode(4, 4)
    px4.sent.clear()
    px4.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    seen: list[tuple[int, int]] = []

    def done() -> bool:
        seen.extend((m.seq, m.mission_state) for m in px4.sent if m.get_type() == "MISSION_CURRENT")
        px4.sent.clear()
        return not px4.ap.armed

    px4.run_until(done, 120)
    order = [s for s, _ in seen]
    assert sorted(set(order)) == [0, 1, 2, 3] and order == sorted(order)
    assert (order[-1], seen[-1][1]) == (3, M.MISSION_STATE_COMPLETE)
    assert M.MISSION_STATE_ACTIVE in {state for _, state in seen}


def test_arming_in_mission_mode_needs_a_mission(px4: SimVehicle) -> None:
    """PX4 v1.16 takes AUTO.MISSION on the ground without a mission (tests/conformance, "modes")
    and refuses the arming in it; in the air the mode itself is refused."""
    px4.run(1.5)
    assert px4.set_mode(4, 4) == M.MAV_RESULT_ACCEPTED
    assert px4.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert "Arming denied: no valid mission" in px4.texts()
    px4.set_mode(4, 3)
    px4.take_off()
    assert px4.set_mode(4, 4) == M.MAV_RESULT_DENIED
    assert "Mode AUTO.MISSION denied: no mission" in px4.texts()


def test_armed_in_px4s_takeoff_mode_it_takes_off(px4: SimVehicle) -> None:
    px4.run(1.5)
    assert px4.set_mode(4, 2) == M.MAV_RESULT_ACCEPTED and not px4.ap.armed
    assert px4.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    px4.run_until(lambda: -px4.ap.position[2] > 2.0, 20)


def test_ardupilot_auto_is_not_armable_unless_auto_options_say_so(ardupilot: SimVehicle) -> None:
    assert upload(ardupilot, [item(M.MAV_CMD_NAV_WAYPOINT)] + square()) == M.MAV_MISSION_ACCEPTED
    ardupilot.run(1.5)
    assert ardupilot.set_mode(3) == M.MAV_RESULT_ACCEPTED
    assert ardupilot.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_FAILED
    assert "Arm: AUTO mode not armable" in ardupilot.texts()
    param(ardupilot, "AUTO_OPTIONS", 3.0, M.MAV_PARAM_TYPE_INT32)  # allow arming, start without throttle
    assert ardupilot.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    ardupilot.run_until(lambda: -ardupilot.ap.position[2] > 4.0, 30)


def test_ardupilot_flies_auto_after_a_guided_takeoff(ardupilot: SimVehicle) -> None:
    """MAVProxy's way: GUIDED, arm, takeoff, AUTO; the mission's takeoff is done at once."""
    items = [item(M.MAV_CMD_NAV_WAYPOINT)] + square()
    assert upload(ardupilot, items) == M.MAV_MISSION_ACCEPTED
    ardupilot.run(1.5)
    assert ardupilot.set_mode(4) == M.MAV_RESULT_ACCEPTED
    assert ardupilot.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert ardupilot.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 6.0) == M.MAV_RESULT_ACCEPTED
    ardupilot.run_until(lambda: ardupilot.ap.landed_state == M.MAV_LANDED_STATE_IN_AIR, 20)
    ardupilot.sent.clear()
    assert ardupilot.set_mode(3) == M.MAV_RESULT_ACCEPTED
    texts: list[str] = []

    def done() -> bool:
        texts.extend(ardupilot.texts())
        ardupilot.sent.clear()
        return not ardupilot.ap.armed

    ardupilot.run_until(done, 120)
    assert [t for t in texts if t.startswith(("Mission:", "Reached"))] == [
        "Mission: 1 Takeoff",
        "Reached command #1",
        "Mission: 2 WP",
        "Reached command #2",
        "Mission: 3 WP",
        "Reached command #3",
        "Mission: 4 Land",
        "Reached command #4",
    ]
    assert np.hypot(*(ardupilot.ap.position[:2] - [20.0, 20.0])) < 2.5  # WPNAV_RADIUS is 2 m


def test_mission_start_starts_ardupilot_auto_on_the_ground(ardupilot: SimVehicle) -> None:
    assert upload(ardupilot, [item(M.MAV_CMD_NAV_WAYPOINT)] + square()) == M.MAV_MISSION_ACCEPTED
    ardupilot.run(1.5)
    param(ardupilot, "AUTO_OPTIONS", 1.0, M.MAV_PARAM_TYPE_INT32)
    ardupilot.set_mode(3)
    assert ardupilot.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    ardupilot.run(1.0)
    assert ardupilot.ap.on_ground  # armed in AUTO, waiting for its start
    assert ardupilot.command(M.MAV_CMD_MISSION_START) == M.MAV_RESULT_ACCEPTED
    ardupilot.run_until(lambda: -ardupilot.ap.position[2] > 4.0, 30)


def _current_item(sim: SimVehicle) -> int:
    """The mission item the navigator is on (a mission must be loaded)."""
    navigator = sim.ap.mission.navigator
    assert navigator is not None, "no mission loaded"
    return navigator.current


def test_loiter_time_and_change_speed(px4: SimVehicle) -> None:
    speeds: list[float] = []
    items = [
        item(M.MAV_CMD_NAV_TAKEOFF, alt=5.0, here=True),
        item(M.MAV_CMD_DO_CHANGE_SPEED, p1=1.0, p2=2.0, frame=M.MAV_FRAME_MISSION),
        item(M.MAV_CMD_NAV_WAYPOINT, 40.0, 0.0, 5.0, p2=1.0),
        item(M.MAV_CMD_NAV_LOITER_TIME, 40.0, 0.0, 5.0, p1=6.0),
        item(M.MAV_CMD_NAV_LAND, here=True),
    ]
    assert upload(px4, items) == M.MAV_MISSION_ACCEPTED
    px4.run(1.5)
    px4.set_mode(4, 4)
    px4.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    px4.run_until(lambda: px4.ap.position[0] > 10.0, 30)
    for _ in range(50):
        px4.run(0.1)
        speeds.append(float(np.hypot(*px4.ap.model.velocity_ned[:2])))
    assert max(speeds) == pytest.approx(2.0, abs=0.15)  # DO_CHANGE_SPEED, not MPC_XY_CRUISE's 5
    px4.run_until(lambda: _current_item(px4) == 3, 60)
    t = px4.run_until(lambda: _current_item(px4) == 4, 30)
    assert 6.0 <= t <= 7.0  # the loiter's 6 s, from its arrival


def test_jump_repeats_and_rtl_ends_the_mission(px4: SimVehicle) -> None:
    items = [
        item(M.MAV_CMD_NAV_TAKEOFF, alt=5.0, here=True),
        item(M.MAV_CMD_NAV_WAYPOINT, 12.0, 0.0, 5.0, p2=1.0),
        item(M.MAV_CMD_NAV_WAYPOINT, 0.0, 0.0, 5.0, p2=1.0),
        item(M.MAV_CMD_DO_JUMP, p1=1.0, p2=2.0, frame=M.MAV_FRAME_MISSION),
        item(M.MAV_CMD_NAV_RETURN_TO_LAUNCH),
    ]
    param(px4, "RTL_RETURN_ALT", 8.0)
    reached = fly_px4_mission(px4, items, timeout_s=200)
    assert reached == [0, 1, 2, 1, 2, 1, 2, 4]  # the jump twice, then the return


def test_a_return_goes_to_the_nearest_rally_point(px4: SimVehicle) -> None:
    rally = [item(M.MAV_CMD_NAV_RALLY_POINT, 60.0, 0.0, 10.0), item(M.MAV_CMD_NAV_RALLY_POINT, -80.0, 0.0, 10.0)]
    assert upload(px4, rally, RALLY) == M.MAV_MISSION_ACCEPTED
    assert len(download(px4, RALLY)) == 2
    param(px4, "RTL_RETURN_ALT", 6.0)
    px4.take_off()
    px4.ap.reposition(np.array([45.0, 0.0, -5.0]))
    px4.run(20.0)
    assert px4.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH) == M.MAV_RESULT_ACCEPTED
    px4.run_until(lambda: not px4.ap.armed, 60)
    assert px4.ap.position[0] == pytest.approx(60.0, abs=0.6)


# ---------------------------------------------------------------------------------------- fence
def polygon(half: float) -> list[dict]:
    corners = [(half, half), (half, -half), (-half, -half), (-half, half)]
    cmd = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
    return [item(cmd, n, e, p1=4.0, frame=M.MAV_FRAME_GLOBAL_INT) for n, e in corners]


def fly_out(sim: SimVehicle, north_m: float) -> None:
    sim.velocity(0.0, 0.0, 0.0)
    sim.set_mode(6 if sim.ap.persona.name == "px4" else 4)
    while sim.ap.failsafes.breach is None and sim.ap.position[0] < north_m:
        sim.stream(0.5, 3.0)


def test_px4_holds_at_a_polygon_fence_breach(px4: SimVehicle) -> None:
    assert upload(px4, polygon(30.0), FENCE) == M.MAV_MISSION_ACCEPTED
    px4.take_off()
    fly_out(px4, 60.0)
    assert px4.ap.failsafes.breach is not None and 30.0 < px4.ap.position[0] < 32.5
    assert px4.ap.mode.value == "hold"  # GF_ACTION 2: hold
    sys_status = [m for m in px4.sent if m.get_type() == "SYS_STATUS"]
    px4.run(1.1)
    sys_status = [m for m in px4.sent if m.get_type() == "SYS_STATUS"]
    assert sys_status and not sys_status[-1].onboard_control_sensors_health & M.MAV_SYS_STATUS_GEOFENCE
    assert any(t.startswith("Fence breached: boundary") for t in px4.texts())


def test_ardupilot_enforces_its_fence_only_when_enabled(ardupilot: SimVehicle) -> None:
    """FENCE_ENABLE 0 (its default): no breach; 1: FENCE_RADIUS's circle, then FENCE_ACTION 1,
    RTL. FENCE_STATUS says so."""
    param(ardupilot, "FENCE_RADIUS", 40.0)
    ardupilot.run(1.5)
    ardupilot.set_mode(4)
    ardupilot.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    ardupilot.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0)
    ardupilot.run_until(lambda: not ardupilot.ap._taking_off, 20)
    fly_out(ardupilot, 45.0)
    assert ardupilot.ap.failsafes.breach is None
    ardupilot.sent.clear()
    assert ardupilot.command(M.MAV_CMD_DO_FENCE_ENABLE, 1) == M.MAV_RESULT_ACCEPTED
    ardupilot.run(0.2)
    assert ardupilot.ap.failsafes.breach is not None and ardupilot.ap.mode.value == "rtl"
    ardupilot.run(1.1)
    status = ardupilot.last("FENCE_STATUS")
    assert (status.breach_status, status.breach_count, status.breach_type) == (1, 1, M.FENCE_BREACH_BOUNDARY)


def _guided_at_5m(ardupilot: SimVehicle) -> None:
    ardupilot.run(1.5)
    ardupilot.set_mode(4)
    ardupilot.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    ardupilot.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0)
    ardupilot.run_until(lambda: not ardupilot.ap._taking_off, 20)


def test_ardupilot_stops_a_guided_velocity_at_its_fence_and_slides_along_it(ardupilot: SimVehicle) -> None:
    """AVOID_ENABLE's fence bit (on by default): 3 m/s north in GUIDED stops FENCE_MARGIN inside
    a 30 m FENCE_RADIUS, without a breach; what runs along the fence is kept (ArduCopter 4.7
    SITL did the same: tests/conformance, "fence")."""
    param(ardupilot, "FENCE_RADIUS", 30.0)
    param(ardupilot, "FENCE_ENABLE", 1.0, M.MAV_PARAM_TYPE_INT8)
    _guided_at_5m(ardupilot)
    ardupilot.stream(25.0, 3.0)
    north = ardupilot.ap.position[0]
    assert ardupilot.ap.failsafes.breach is None and ardupilot.ap.mode is Mode.OFFBOARD
    assert 27.0 < north <= 28.0 and abs(ardupilot.vehicle.model.velocity_ned[0]) < 0.1
    ardupilot.stream(3.0, 3.0, 2.0)  # north-east: it slides east along the fence
    assert ardupilot.ap.position[1] > 3.0 and np.hypot(*ardupilot.ap.position[:2]) <= 28.0 + 0.1


def test_ardupilot_without_fence_avoidance_breaches_and_returns(ardupilot: SimVehicle) -> None:
    param(ardupilot, "FENCE_RADIUS", 30.0)
    param(ardupilot, "FENCE_ENABLE", 1.0, M.MAV_PARAM_TYPE_INT8)
    param(ardupilot, "AVOID_ENABLE", 0.0, M.MAV_PARAM_TYPE_INT8)
    _guided_at_5m(ardupilot)
    ardupilot.stream(15.0, 3.0)
    assert ardupilot.ap.failsafes.breach_count == 1 and ardupilot.ap.mode is Mode.RTL


def test_px4_ceiling_from_gf_max_ver_dist(px4: SimVehicle) -> None:
    param(px4, "GF_MAX_VER_DIST", 6.0)
    param(px4, "GF_ACTION", 5.0, M.MAV_PARAM_TYPE_INT32)  # land
    px4.enter_offboard()
    px4.stream(5.0, 0.0, 0.0, -1.5)
    assert px4.ap.failsafes.breach_count == 1 and px4.ap.mode.value == "land"  # GF_ACTION 5
    assert px4.ap.failsafes.breach is None and -px4.ap.position[2] < 6.0  # back under it, descending


# ---------------------------------------------------------------------------------------- fuzz
_PARAMS = st.one_of(st.floats(-1e6, 1e6, width=32), st.sampled_from([0.0, -1.0, -2.0, 1.0, 2.0, math.nan, math.inf]))
_ITEM = st.builds(
    lambda cmd, north, east, alt, p1, p2, here: item(cmd, north, east, alt, p1, p2, here=here),
    st.sampled_from(
        [
            M.MAV_CMD_NAV_WAYPOINT,
            M.MAV_CMD_NAV_TAKEOFF,
            M.MAV_CMD_NAV_LAND,
            M.MAV_CMD_NAV_LOITER_TIME,
            M.MAV_CMD_NAV_LOITER_UNLIM,
            M.MAV_CMD_NAV_RETURN_TO_LAUNCH,
            M.MAV_CMD_DO_CHANGE_SPEED,
            M.MAV_CMD_DO_JUMP,
        ]
    ),
    st.floats(-300, 300),
    st.floats(-300, 300),
    st.floats(-50, 200),
    _PARAMS,
    _PARAMS,
    st.booleans(),
)


@pytest.mark.parametrize("persona", ["px4", "ardupilot"])
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(items=st.lists(_ITEM, min_size=1, max_size=8), fence=st.booleans())
def test_any_accepted_mission_flies_without_harm(persona: str, items: list[dict], fence: bool) -> None:
    """Whatever list an upload gets accepted, flying it for a minute leaves the vehicle sane:
    no handler error, finite state, never below the ground nor farther than a minute's flight."""
    sim = SimVehicle(persona)
    try:
        if persona == "ardupilot":
            items = [item(M.MAV_CMD_NAV_WAYPOINT)] + items
            param(sim, "AUTO_OPTIONS", 3.0, M.MAV_PARAM_TYPE_INT32)
        if fence:
            upload(sim, polygon(60.0), FENCE)
        accepted = upload(sim, items) == M.MAV_MISSION_ACCEPTED
        sim.run(1.5)
        if accepted:
            sim.set_mode(*((4, 4) if persona == "px4" else (3,)))
        sim.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        for _ in range(60):
            sim.run(1.0)
            assert np.all(np.isfinite(sim.ap.position)) and sim.ap.position[2] <= 1e-6
            assert np.hypot(*sim.ap.position[:2]) < 60 * 15.0  # 60 s at most at the 12 m/s limit
        assert not sim.vehicle.handler_errors, sim.vehicle.handler_errors
        download(sim)
    finally:
        sim.close()
