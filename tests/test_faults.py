"""Faults: the plan a process plays, the vehicle's failsafes that answer them, the companion's
link loss, and the scenario fields that script them (the runs are in test_fault_runs.py)."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as mavlink

from agents.companion.autopilot_link import LINK_LOSS_S, Companion, Phase
from agents.scenario import ScenarioError, parse_scenario
from contracts.faults import BatteryFault, DelayLine, FaultPlan, GpsLoss, Impairment, LinkFault, Window
from contracts.geo import Home
from contracts.units import NS
from harness.run.fault_plan import plan_of
from harness.run.faults import Radio
from tests.sim import SimVehicle
from vehicles.autopilot.personas import Mode

M = mavlink


# ----------------------------------------------------------------------------- the plan
def test_a_fault_plan_goes_through_its_json_unchanged() -> None:
    plan = FaultPlan(
        link=(LinkFault(Window(1 * NS, 3 * NS), 0.25, 200_000_000),),
        gps=(GpsLoss(Window(5 * NS)),),
        battery=(BatteryFault(7 * NS, 0.1),),
    )
    assert FaultPlan.from_json(plan.to_json()) == plan


@pytest.mark.parametrize(
    "text",
    [
        "[]",
        "not json",
        '{"link": 3}',
        '{"link": [{"window": {"start_ns": 0, "end_ns": null}, "drop": 2.0, "delay_ns": 0}]}',
        '{"link": [{"window": {"start_ns": -1, "end_ns": null}, "drop": 0.1, "delay_ns": 0}]}',
        '{"gps": [{"window": {"start_ns": 5, "end_ns": 5}}]}',
        '{"battery": [{"at_ns": 1, "remaining": "low"}]}',
        '{"battery": [{"at_ns": true, "remaining": 0.1}]}',
        '{"other": []}',
    ],
)
def test_a_malformed_fault_plan_is_refused_with_a_reason(text: str) -> None:
    with pytest.raises(ValueError, match="faults|fault's|battery fault"):
        FaultPlan.from_json(text)


def test_an_impairment_is_the_same_for_the_same_seed_and_drops_about_its_share() -> None:
    faults = (LinkFault(Window(0), drop=0.3, delay_ns=5),)
    one, two, other = (Impairment(faults, seed) for seed in ("s", "s", "t"))
    fates = [one.fate(t) for t in range(2000)]
    assert fates == [two.fate(t) for t in range(2000)]
    assert fates != [other.fate(t) for t in range(2000)]
    lost = sum(f is None for f in fates)
    assert 500 < lost < 700  # 30 % of 2000, within about 5 standard deviations
    assert all(f == t + 5 for t, f in enumerate(fates) if f is not None)


def test_an_impairment_draws_only_while_a_fault_holds() -> None:
    imp = Impairment((LinkFault(Window(10, 20), drop=1.0),), "s")
    assert [imp.fate(t) for t in (0, 9, 10, 19, 20)] == [0, 9, None, None, 20]
    assert imp.dropped == 2


def test_a_delay_line_hands_out_in_arrival_order_first_in_first_out_on_ties() -> None:
    line: DelayLine[str] = DelayLine()
    for arrive, item in ((5, "a"), (3, "b"), (5, "c"), (1, "d")):
        line.put(arrive, item)
    assert line.due(0) == []
    assert line.due(5) == ["d", "b", "a", "c"]
    assert len(line) == 0


# ----------------------------------------------------------------------------- the scenario
BASE = """
name = "f"
duration_s = 30.0
[environment]
size_m = [100.0, 100.0]
[agents]
policy = "builtin:pace"
max_speed = 3.0
observation_range_m = 30.0
neighbours = 2
decision_hz = 10.0
[[vehicles]]
start = [0.0, -20.0]
target = [0.0, 20.0]
[[vehicles]]
start = [10.0, -20.0]
target = [10.0, 20.0]
"""


def _timeline(*events: str) -> str:
    return BASE + "".join(f"\n[[timeline]]\n{e}\n" for e in events)


def test_faults_are_read_with_their_units_and_kept_apart_from_the_events() -> None:
    s = parse_scenario(
        _timeline(
            'action = "link"\nvehicles = [1]\nat_s = 4.0\ndrop_percent = 25\ndelay_ms = 150\nfor_s = 2',
            'action = "battery"\nvehicles = [0]\nat_s = 6.0\nlevel_percent = 8',
            'action = "freeze"\nprocess = "recorder"\nat_s = 3.0\nfor_s = 1.5',
            'action = "drop_payload"\nvehicles = [0]\non = "arrival"',
        )
    )
    link, battery, freeze = s.faults
    assert link.fault is not None and (link.fault.drop, link.fault.delay_ms, link.fault.for_s) == (0.25, 150.0, 2.0)
    assert battery.fault is not None and battery.fault.level == pytest.approx(0.08)
    assert freeze.fault is not None and (freeze.fault.process, freeze.vehicles) == ("recorder", ())
    assert [e.action for e in s.events] == ["drop_payload"]
    plan = plan_of(s, 1)
    assert plan is not None and plan.link == (LinkFault(Window(4 * NS, 6 * NS), 0.25, 150_000_000),)
    zero = plan_of(s, 0)
    assert zero is not None and not zero.link and not zero.gps
    assert [b.at_ns for b in zero.battery] == [6 * NS]
    assert [b.remaining for b in zero.battery] == pytest.approx([0.08])


@pytest.mark.parametrize(
    ("event", "field", "reason"),
    [
        ('action = "kill"\nprocess = "agent"\nat_s = 3', "timeline[0].vehicles", "required"),
        ('action = "kill"\nprocess = "pilot"\nvehicles = [0]\nat_s = 3', "timeline[0].process", "must be one of"),
        ('action = "kill"\nprocess = "recorder"\nvehicles = [0]\nat_s = 3', "timeline[0].vehicles", "one process"),
        ('action = "freeze"\nprocess = "agent"\nvehicles = [0]\nat_s = 3', "timeline[0].for_s", "required"),
        ('action = "link"\nvehicles = [0]\nat_s = 3', "timeline[0]", "drop_percent > 0 or delay_ms > 0"),
        ('action = "link"\nvehicles = [0]\nat_s = 3\ndrop_percent = 120', "timeline[0].drop_percent", "[0, 100]"),
        ('action = "radio"\nvehicles = [0]\non = "arrival"\ndelay_ms = 5', "timeline[0].on", "give at_s"),
        ('action = "battery"\nvehicles = [0]\nat_s = 3', "timeline[0].level_percent", "required"),
        ('action = "gps_loss"\nvehicles = [0]\nat_s = 3\nlevel_percent = 3', "timeline[0].level_percent", "takes no"),
        (
            'action = "new_target"\nvehicles = [0]\nat_s = 3\ntargets = [[1.0, 1.0]]\nfor_s = 2',
            "timeline[0].for_s",
            "takes no",
        ),
    ],
)
def test_a_bad_fault_is_refused_by_field(event: str, field: str, reason: str) -> None:
    with pytest.raises(ScenarioError) as err:
        parse_scenario(_timeline(event), "f.toml")
    assert any(p.field.startswith(field) and reason in p.reason for p in err.value.problems), err.value


# ----------------------------------------------------------------------------- the vehicle
def _mode(sim: SimVehicle) -> Mode:
    """The vehicle's mode now (a call: each read is fresh, not what an earlier assert narrowed)."""
    return sim.ap.mode


def _flying(persona: str, **config: object) -> SimVehicle:
    """A vehicle in offboard/guided flight at 5 m, its setpoints stopped at the returned time."""
    sim = SimVehicle(persona, **config)
    sim.run(1.5)
    p = sim.ap.persona
    if p.takeoff_needs_guided:
        sim.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, *p.set_mode_params(Mode.OFFBOARD))
    assert sim.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    alt = 5.0 + (sim.vehicle.config.home.alt_m if persona == "px4" else 0.0)
    sim.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, alt)
    sim.run_until(lambda: -sim.ap.position[2] > 4.8, 20.0)
    sim.run(3.0)
    for _ in range(10):
        _setpoint(sim, 1.0)
        sim.run(0.1)
    if not p.setpoints_need_offboard_mode:
        sim.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, *p.set_mode_params(Mode.OFFBOARD))
    for _ in range(20):
        _setpoint(sim, 1.0)
        sim.run(0.1)
    assert _mode(sim) is Mode.OFFBOARD and not sim.ap.on_ground
    return sim


def _setpoint(sim: SimVehicle, vn: float) -> None:
    sim.deliver(
        sim.client.set_position_target_local_ned_encode(
            0, 1, 1, M.MAV_FRAME_LOCAL_NED, 3527, 0, 0, 0, vn, 0, 0, 0, 0, 0, 0, 0
        )
    )


def _stream_until(sim: SimVehicle, t_ns: int) -> None:
    """The agent's 10 Hz setpoints until ``t_ns``."""
    while sim.clock.t < t_ns:
        _setpoint(sim, 1.0)
        sim.run(0.1)


def _texts(sim: SimVehicle) -> list[str]:
    return [m.text for m in sim.sent if m.get_type() == "STATUSTEXT"]


def test_px4_falls_back_to_position_mode_when_its_offboard_setpoints_stop_and_descends_without_a_pilot() -> None:
    """COM_OBL_RC_ACT 0 (the default): POSCTL at COM_OF_LOSS_T, and with no sticks PX4's emergency
    descent at MPC_LAND_SPEED, to the ground and a disarm (PX4 v1.16.2 SITL: tests/conformance)."""
    sim = _flying("px4")
    sim.sent.clear()
    sim.run(1.05)
    assert _mode(sim) is Mode.NO_PILOT_POSCTL and "Failsafe: offboard signal lost, position mode" in _texts(sim)
    sim.run(2.0)
    assert sim.last("HEARTBEAT").custom_mode == 3 << 16  # POSCTL
    assert sim.vehicle.model.velocity_ned[2] == pytest.approx(sim.ap.settings.land_speed, abs=0.1)
    sim.run_until(lambda: not sim.ap.armed, 30.0)
    assert "Landing detected, disarmed" in _texts(sim)
    sim.close()


def test_px4_with_com_obl_rc_act_land_holds_then_lands_after_com_fail_act_t() -> None:
    sim = _flying("px4", params=(("COM_OBL_RC_ACT", 4.0),))
    sim.sent.clear()
    sim.run(1.05)
    assert _mode(sim) is Mode.HOLD and "Failsafe: offboard signal lost, holding" in _texts(sim)
    sim.run(4.8)
    assert _mode(sim) is Mode.HOLD
    sim.run(0.3)
    assert _mode(sim) is Mode.LAND and "Failsafe activated: switching to land" in _texts(sim)
    sim.run_until(lambda: not sim.ap.armed, 30.0)
    sim.close()


def test_px4_with_com_obl_rc_act_hold_stays_in_the_hold() -> None:
    sim = _flying("px4", params=(("COM_OBL_RC_ACT", 5.0),))
    sim.run(15.0)
    assert _mode(sim) is Mode.HOLD and not sim.ap.on_ground
    sim.close()


def test_a_mode_change_during_the_hold_cancels_px4s_delayed_landing() -> None:
    sim = _flying("px4", params=(("COM_OBL_RC_ACT", 4.0),))
    sim.run(2.0)
    assert _mode(sim) is Mode.HOLD
    p = sim.ap.persona
    sim.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, *p.set_mode_params(Mode.RTL))
    sim.run(8.0)
    assert _mode(sim) is Mode.RTL
    sim.close()


def test_ardupilot_stops_after_guid_timeout_and_holds_without_landing() -> None:
    sim = _flying("ardupilot")
    sim.run(15.0)
    assert _mode(sim) is Mode.OFFBOARD and not sim.ap.on_ground
    v = sim.vehicle.model.velocity_ned
    assert math.hypot(v[0], v[1]) < 0.1
    sim.close()


@pytest.mark.parametrize(
    ("persona", "text"),
    [("px4", "no position estimate, descending"), ("ardupilot", "EKF Failsafe: changed to LAND Mode")],
)
def test_a_gps_loss_stops_the_position_and_lands_without_one(persona: str, text: str) -> None:
    start = 20 * NS
    sim = _flying(persona, faults=FaultPlan(gps=(GpsLoss(Window(start)),)))
    _stream_until(sim, start + NS // 10)
    sim.sent.clear()
    _stream_until(sim, start + NS // 2)
    sent = {m.get_type() for m in sim.sent}
    assert "LOCAL_POSITION_NED" not in sent and ("GLOBAL_POSITION_INT" in sent) == (persona == "ardupilot")
    gps = sim.vehicle.telemetry.build(M.MAVLINK_MSG_ID_GPS_RAW_INT)
    assert gps is not None and (gps.fix_type, gps.satellites_visible) == (M.GPS_FIX_TYPE_NO_FIX, 0)
    status = sim.vehicle.telemetry.build(M.MAVLINK_MSG_ID_SYS_STATUS)
    assert status is not None
    assert not status.onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_GPS
    assert _mode(sim) is Mode.OFFBOARD
    _stream_until(sim, start + 11 * NS // 10)
    assert _mode(sim) is Mode.LAND and any(text in t for t in _texts(sim))
    ne = sim.ap.position[:2].copy()
    sim.run_until(lambda: sim.ap.on_ground, 30.0)
    sim.close()
    assert math.dist(ne, sim.ap.position[:2]) < 2.0


def test_a_battery_fault_at_the_critical_level_lands_px4_when_com_low_bat_act_says_so() -> None:
    at = 20 * NS
    sim = _flying("px4", params=(("COM_LOW_BAT_ACT", 2.0),), faults=FaultPlan(battery=(BatteryFault(at, 0.06),)))
    sim.sent.clear()
    sim.run((at - sim.clock.t) / NS + 0.2)
    assert "Critical battery level! Land now" in _texts(sim) and _mode(sim) is Mode.HOLD
    assert sim.ap.battery_pct == pytest.approx(6.0, abs=0.1)
    sim.run(5.0)
    assert _mode(sim) is Mode.LAND
    sim.close()


def test_px4s_default_battery_action_lands_at_the_emergency_level() -> None:
    """PX4 v1.16's COM_LOW_BAT_ACT default, 3: a return at the critical level, a landing at the
    emergency level (after the COM_FAIL_ACT_T hold); with 0 it only warns."""
    sim = _flying("px4", faults=FaultPlan(battery=(BatteryFault(20 * NS, 0.03),)))
    _stream_until(sim, 25 * NS)
    assert "Emergency battery level! Landing" in _texts(sim)
    assert _mode(sim) is Mode.LAND
    sim.close()
    warned = _flying(
        "px4", params=(("COM_LOW_BAT_ACT", 0.0),), faults=FaultPlan(battery=(BatteryFault(20 * NS, 0.03),))
    )
    _stream_until(warned, 25 * NS)
    assert "Emergency battery level! Landing" in _texts(warned) and _mode(warned) is Mode.OFFBOARD
    warned.close()


def test_ardupilot_lands_at_once_on_its_critical_battery_level() -> None:
    params = (("BATT_CRT_MAH", 500.0), ("BATT_FS_CRT_ACT", 1.0))
    sim = _flying("ardupilot", params=params, faults=FaultPlan(battery=(BatteryFault(20 * NS, 0.1),)))
    sim.run((20 * NS - sim.clock.t) / NS + 0.2)
    assert _mode(sim) is Mode.LAND and "Battery 1 is critical" in _texts(sim)
    sim.close()


def test_a_cut_link_loses_the_setpoints_and_a_delayed_one_takes_them_late() -> None:
    cut = _flying("px4", faults=FaultPlan(link=(LinkFault(Window(20 * NS), drop=1.0),)))
    _stream_until(cut, 21 * NS)
    assert _mode(cut) is Mode.NO_PILOT_POSCTL  # nothing got through: the offboard loss
    cut.close()
    late = _flying("px4", faults=FaultPlan(link=(LinkFault(Window(20 * NS), delay_ns=500_000_000),)))
    _stream_until(late, 23 * NS)
    assert _mode(late) is Mode.OFFBOARD
    late.sent.clear()
    late.run(0.6)  # the stream has stopped; what was sent in its last 0.5 s arrives now
    assert "Failsafe: offboard signal lost, position mode" not in _texts(late)
    late.run(1.5)  # the loss at 1 s after the last arrival, its text 0.5 s late too
    assert "Failsafe: offboard signal lost, position mode" in _texts(late)
    late.close()


# ----------------------------------------------------------------------------- the companion
def test_the_companion_is_lost_when_its_vehicle_falls_silent_and_back_when_it_speaks() -> None:
    vehicle = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    c = Companion(mavlink.MAVLink(None, srcSystem=1, srcComponent=191), 1, Home(), 5.0, 0.1)
    parser = mavlink.MAVLink(None)

    def beat() -> None:
        hb = vehicle.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 0, 0, M.MAV_STATE_STANDBY)
        for m in parser.parse_buffer(hb.pack(vehicle)) or []:
            c.ingest(m)

    def phase() -> Phase:  # read afresh each time: not narrowed by the asserts before
        return c.phase

    t = 0
    for _ in range(5):
        beat()
        c.step(t, None)
        t += NS
    before = c.phase
    assert before is not Phase.LOST
    for _ in range(int(LINK_LOSS_S * 10) + 2):
        c.step(t, None)
        t += NS // 10
    assert phase() is Phase.LOST and ("link_lost", {"silent_s": 3.1}) in c.notes
    assert not c.step(t, None, setpoints=True) or all(
        m.get_type() != "SET_POSITION_TARGET_LOCAL_NED" for m in c.step(t, None)
    )
    beat()
    c.step(t, None)
    assert phase() is before


# ----------------------------------------------------------------------------- the radio
def test_the_radio_passes_untouched_rows_as_the_medium_made_them() -> None:
    radio = Radio({0: (), 1: ()}, seed=1)
    assert not radio
    assert radio.carry(0, [[1], [0]], {0: b"a", 1: b"b"}) == [[b"b"], [b"a"]]


def test_the_radio_delays_a_faulty_senders_states_and_keeps_the_newest() -> None:
    radio = Radio({1: (LinkFault(Window(0), delay_ns=2 * NS),)}, seed=1)
    heard = []
    for k in range(5):
        heard.append(radio.carry(k * NS, [[1], [0]], {0: b"a%d" % k, 1: b"b%d" % k}))
    assert [h[0] for h in heard] == [[], [], [b"b0"], [b"b1"], [b"b2"]]
    assert [h[1] for h in heard] == [[], [], [b"a0"], [b"a1"], [b"a2"]]  # its own hearing too
