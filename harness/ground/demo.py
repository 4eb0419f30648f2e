"""``swarm demo``: start one vehicle process and fly it with a scripted ground station.

The flight MAVSDK's offboard example makes: arm, take off, 2 m/s north for 5 s, stop, land.
"""

from __future__ import annotations

import math
import time

from contracts.errors import HarnessError
from harness.ground.gcs import GroundStation, M, vehicle_process

FLY_SPEED = 2.0
FLY_SECONDS = 5.0


def _say(text: str) -> None:
    print(f"[demo] {text}", flush=True)


def _take_off(gcs: GroundStation, persona: str) -> None:
    gcs.wait("SYS_STATUS", 15, lambda m: m.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK)
    _say("pre-arm checks pass")
    if persona == "ardupilot":
        _expect(gcs.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4), "GUIDED")
    _expect(gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1), "arm")
    height = math.nan if persona == "px4" else 2.5
    _expect(gcs.command(M.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 6), height), "takeoff")
    gcs.wait("EXTENDED_SYS_STATE", 20, lambda m: m.landed_state == M.MAV_LANDED_STATE_IN_AIR)
    _say(f"airborne at {gcs.wait('GLOBAL_POSITION_INT').relative_alt / 1000:.2f} m")


def _expect(result: int, what: str) -> None:
    if result != M.MAV_RESULT_ACCEPTED:
        raise HarnessError(f"{what} refused (MAV_RESULT {result})")
    _say(f"{what}: accepted")


def _fly_north(gcs: GroundStation, persona: str) -> float:
    start = gcs.wait("LOCAL_POSITION_NED")
    gcs.velocity(0.0, 0.0, 0.0, mask=2503)
    if persona == "px4":
        _expect(gcs.set_mode_px4(6), "OFFBOARD")
    end = time.monotonic() + FLY_SECONDS
    while time.monotonic() < end:  # a setpoint with every 10 Hz position report
        gcs.wait("LOCAL_POSITION_NED", 2)
        gcs.velocity(FLY_SPEED, 0.0, 0.0, mask=2503)
    stop = time.monotonic() + 2.0
    while time.monotonic() < stop:
        gcs.wait("LOCAL_POSITION_NED", 2)
        gcs.velocity(0.0, 0.0, 0.0, mask=2503)
    here = gcs.wait("LOCAL_POSITION_NED")
    _say(f"flew {here.x - start.x:.2f} m north")
    return here.x - start.x


def fly_demo(persona: str = "px4") -> int:
    """Returns 0 when the vehicle flew about 10 m and landed, 1 otherwise."""
    try:
        with vehicle_process("--persona", persona) as (_, gcs):
            _say(f"vehicle up ({persona} persona, system id 1)")
            _take_off(gcs, persona)
            distance = _fly_north(gcs, persona)
            _expect(gcs.command(M.MAV_CMD_NAV_LAND), "land")
            gcs.wait("HEARTBEAT", 30, lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
            _say("landed and disarmed")
    except HarnessError as exc:
        _say(f"failed: {exc}")
        return 1
    ok = abs(distance - FLY_SPEED * FLY_SECONDS) < 1.5
    _say("success" if ok else "the vehicle did not fly the expected distance")
    return 0 if ok else 1
