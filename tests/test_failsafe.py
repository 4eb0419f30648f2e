"""The ground station link-loss failsafe of each persona: PX4's NAV_DLL_ACT after COM_DL_LOSS_T
(and a COM_FAIL_ACT_T hold), ArduPilot's FS_GCS_ENABLE after FS_GCS_TIMEOUT, watching the
heartbeats each firmware counts."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as mavlink

from tests.sim import SimVehicle
from tests.test_missions import param
from vehicles.autopilot.personas import Mode

M = mavlink


def gcs_heartbeat(sim: SimVehicle, mav_type: int = M.MAV_TYPE_GCS) -> None:
    sim.deliver(sim.client.heartbeat_encode(mav_type, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE))


def fly(sim: SimVehicle) -> None:
    """Airborne in a hold at about 5 m."""
    sim.run(1.5)
    if sim.ap.persona.name == "px4":
        sim.take_off(sim.vehicle.home.alt_m + 5.0)
    else:
        sim.set_mode(4)
        sim.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        sim.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0)
        sim.run_until(lambda: not sim.ap._taking_off, 20)


def heartbeats_for(sim: SimVehicle, seconds: float, **kwargs: int) -> None:
    for _ in range(int(seconds)):
        gcs_heartbeat(sim, **kwargs)
        sim.run(1.0)


@pytest.mark.parametrize(
    ("persona", "name", "action", "timeout_name", "timeout", "mode", "text"),
    [
        ("px4", "NAV_DLL_ACT", 2, "COM_DL_LOSS_T", 5, "rtl", "Connection to ground station lost"),
        ("px4", "NAV_DLL_ACT", 3, "COM_DL_LOSS_T", 5, "land", "Connection to ground station lost"),
        ("ardupilot", "FS_GCS_ENABLE", 5, "FS_GCS_TIMEOUT", 3, "land", "GCS Failsafe"),
        ("ardupilot", "FS_GCS_ENABLE", 1, "FS_GCS_TIMEOUT", 3, "rtl", "GCS Failsafe"),
    ],
)
def test_a_silent_ground_station_fires_the_personas_failsafe(
    persona: str, name: str, action: int, timeout_name: str, timeout: float, mode: str, text: str
) -> None:
    sim = SimVehicle(persona)
    kind = M.MAV_PARAM_TYPE_INT32 if persona == "px4" else M.MAV_PARAM_TYPE_INT8
    param(sim, name, action, kind)
    param(sim, timeout_name, timeout, M.MAV_PARAM_TYPE_INT32 if persona == "px4" else M.MAV_PARAM_TYPE_REAL32)
    fly(sim)
    before = sim.ap.mode
    heartbeats_for(sim, 10)
    assert not sim.ap.failsafes.gcs_lost and sim.ap.mode is before
    timeout += sim.ap.persona.gcs_heartbeat_timeout_s  # PX4: 2.5 s before COM_DL_LOSS_T starts
    waited = sim.run_until(lambda: sim.ap.failsafes.gcs_lost, timeout + 2)
    assert timeout - 1.0 < waited <= timeout + 0.2  # the last heartbeat was up to 1 s ago
    assert text in sim.texts()
    if persona == "px4":  # PX4 holds COM_FAIL_ACT_T first (PX4 v1.16.2 SITL: tests/conformance, "link_loss")
        delay = sim.ap.settings.failsafe_delay_s
        assert sim.ap.mode is Mode.HOLD
        assert sim.run_until(lambda: sim.ap.mode.value == mode, delay + 0.5) == pytest.approx(delay, abs=0.15)
    assert sim.ap.mode.value == mode
    gcs_heartbeat(sim)
    assert not sim.ap.failsafes.gcs_lost  # regained; the return or landing goes on, as both firmwares do
    assert sim.ap.mode.value == mode


@pytest.mark.parametrize("persona", ["px4", "ardupilot"])
def test_off_by_default_and_never_before_a_ground_station_was_heard(persona: str) -> None:
    sim = SimVehicle(persona)
    fly(sim)
    before = sim.ap.mode
    heartbeats_for(sim, 3)
    sim.run(30.0)
    assert not sim.ap.failsafes.gcs_lost and sim.ap.mode is before  # defaults: NAV_DLL_ACT 0, FS_GCS_ENABLE 0
    other = SimVehicle(persona)
    param(other, "NAV_DLL_ACT" if persona == "px4" else "FS_GCS_ENABLE", 2.0, M.MAV_PARAM_TYPE_INT32)
    fly(other)
    other.run(30.0)  # no ground station ever heard: nothing to lose
    assert not other.ap.failsafes.gcs_lost


def test_what_counts_as_the_ground_station() -> None:
    """PX4: a heartbeat of type GCS; ArduPilot: any heartbeat of system MAV_GCS_SYSID (255)."""
    px4 = SimVehicle("px4")
    param(px4, "NAV_DLL_ACT", 1, M.MAV_PARAM_TYPE_INT32)
    param(px4, "COM_DL_LOSS_T", 5, M.MAV_PARAM_TYPE_INT32)
    fly(px4)
    heartbeats_for(px4, 8, mav_type=M.MAV_TYPE_ONBOARD_CONTROLLER)  # a companion, not a GCS
    assert px4.ap.failsafes.gcs_heard_ns is None and not px4.ap.failsafes.gcs_lost
    ardupilot = SimVehicle("ardupilot")
    param(ardupilot, "MAV_GCS_SYSID", 200, M.MAV_PARAM_TYPE_INT16)
    fly(ardupilot)
    heartbeats_for(ardupilot, 3)  # from system 255: not MAV_GCS_SYSID any more
    assert ardupilot.ap.failsafes.gcs_heard_ns is None


def test_ardupilot_goes_on_with_its_mission_under_option_2() -> None:
    from tests.test_missions import item, square, upload

    sim = SimVehicle("ardupilot")
    param(sim, "FS_GCS_ENABLE", 2, M.MAV_PARAM_TYPE_INT8)
    assert upload(sim, [item(M.MAV_CMD_NAV_WAYPOINT)] + square()) == M.MAV_MISSION_ACCEPTED
    fly(sim)
    heartbeats_for(sim, 2)
    sim.set_mode(3)
    sim.run_until(lambda: sim.ap.failsafes.gcs_lost, 10)
    assert sim.ap.mode.value == "mission" and sim.ap.mission.running
