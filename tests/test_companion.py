"""The companion against what real firmware does, message by message (no vehicle): ArduCopter's
boot resets the mode it accepted, it disarms a vehicle that does not take off, it says why in
STATUSTEXT (once per reason, not per attempt), it answers UNSUPPORTED; a ground station, a
gimbal or a camera heartbeat on the same link is not the autopilot."""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

from agents.companion.autopilot_link import ARM_ATTEMPTS, Companion, Phase
from contracts.geo import Home
from vehicles.autopilot.personas import ArduPilotPersona

M = mavlink
GUIDED, STABILIZE = ArduPilotPersona.GUIDED, 0


def frame(msg: mavlink.MAVLink_message, system: int = 1, component: int = 1) -> mavlink.MAVLink_message:
    """``msg`` as it arrives from ``system``/``component`` (packed and parsed back)."""
    mav = mavlink.MAVLink(None, srcSystem=system, srcComponent=component)
    parsed = mavlink.MAVLink(None).parse_char(msg.pack(mav))
    assert parsed is not None
    return parsed


def heartbeat(
    custom_mode: int, armed: bool = False, autopilot: int = M.MAV_AUTOPILOT_ARDUPILOTMEGA
) -> mavlink.MAVLink_message:
    base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (M.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    return M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, autopilot, base, custom_mode, M.MAV_STATE_STANDBY, 3)


def ack(command: int, result: int = M.MAV_RESULT_ACCEPTED) -> mavlink.MAVLink_message:
    return M.MAVLink_command_ack_message(command, result, 0, 0, 7, 191)


def companion() -> Companion:
    return Companion(mavlink.MAVLink(None, srcSystem=7, srcComponent=191), 0, Home(), 3.0, 0.1)


def commands(c: Companion, now_ns: int) -> list[int]:
    return [m.command for m in c.step(now_ns, None) if m.get_type() == "COMMAND_LONG"]


def test_the_autopilot_is_the_first_autopilot_heartbeat_not_a_gcs_gimbal_or_camera() -> None:
    c = companion()
    c.ingest(frame(heartbeat(0, autopilot=M.MAV_AUTOPILOT_INVALID), system=255, component=190))  # a GCS
    c.ingest(frame(heartbeat(0, autopilot=M.MAV_AUTOPILOT_INVALID), system=1, component=154))  # a gimbal
    assert c.target_system == 0 and c.persona is None
    c.ingest(frame(heartbeat(STABILIZE), system=3, component=1))
    assert c.target_system == 3 and c.persona is not None and c.persona.name == "ardupilot"
    c.ingest(frame(heartbeat(GUIDED, autopilot=M.MAV_AUTOPILOT_PX4), system=4, component=1))  # another vehicle
    assert c.target_system == 3 and c.persona.name == "ardupilot"


def _configured() -> Companion:
    """An ArduPilot companion that asked for GUIDED, had it accepted and saw it."""
    c = companion()
    c.ingest(frame(heartbeat(STABILIZE)))
    now = 0
    while M.MAV_CMD_DO_SET_MODE not in (sent := commands(c, now)):
        for command in sent:
            c.ingest(frame(ack(command)))
        now += 100_000_000
    c.ingest(frame(ack(M.MAV_CMD_DO_SET_MODE)))
    c.ingest(frame(heartbeat(GUIDED)))
    return c


def test_a_mode_the_boot_resets_is_asked_for_again() -> None:
    c = _configured()
    c.step(10**9, None)
    assert not any(cmd.command == M.MAV_CMD_DO_SET_MODE for cmd in c._commands)
    c.ingest(frame(heartbeat(STABILIZE)))  # "ArduPilot Ready": back to the RC's mode
    assert c._commands[0].command == M.MAV_CMD_DO_SET_MODE
    assert ("mode_lost", {"wanted": "OFFBOARD", "mode": "unknown"}) in c.notes


def test_a_vehicle_that_disarms_before_its_takeoff_is_armed_again() -> None:
    c = _configured()
    c.state.home_ne, c.state.time_ns = (0.0, 0.0), 1
    c.phase = Phase.TAKING_OFF
    c.ingest(frame(heartbeat(GUIDED, armed=True)))
    c.ingest(frame(heartbeat(GUIDED, armed=False)))  # DISARM_DELAY passed
    assert c.phase is Phase.ARMING
    assert [cmd.command for cmd in c._commands] == [M.MAV_CMD_COMPONENT_ARM_DISARM]
    assert c._commands[0].max_attempts == ARM_ATTEMPTS


def test_statustext_reasons_are_noted_once_until_they_change() -> None:
    c = companion()
    c.ingest(frame(heartbeat(STABILIZE)))
    for text in ["Arm: Gyros inconsistent"] * 5 + ["PreArm: Need Position Estimate"] * 3:
        c.ingest(frame(M.MAVLink_statustext_message(M.MAV_SEVERITY_CRITICAL, text.encode())))
    c.ingest(frame(M.MAVLink_statustext_message(M.MAV_SEVERITY_INFO, b"EKF3 IMU0 is using GPS")))  # not a reason
    assert [d["text"] for name, d in c.notes if name == "statustext"] == [
        "Arm: Gyros inconsistent",
        "PreArm: Need Position Estimate",
    ]


def test_an_unsupported_command_is_not_asked_again_and_the_sequence_goes_on() -> None:
    c = companion()
    c.ingest(frame(heartbeat(STABILIZE)))
    first = commands(c, 0)[0]
    c.ingest(frame(ack(first, M.MAV_RESULT_UNSUPPORTED)))
    assert all(cmd.command != first or cmd.attempts == 0 for cmd in c._commands)
    assert ("unsupported", {"command": first}) in c.notes and c.phase is not Phase.FAILED


def test_arming_refused_for_a_minute_does_not_fail_the_flight() -> None:
    c = _configured()
    c.state.home_ne, c.state.time_ns = (0.0, 0.0), 1
    now = 2 * 10**9
    for _ in range(120):  # a refusal every 0.5 s for a minute
        sent = commands(c, now)
        for command in sent:
            c.ingest(frame(ack(command, M.MAV_RESULT_TEMPORARILY_REJECTED if command == 400 else 0)))
        now += 500_000_000
    assert c.phase is Phase.ARMING and c.failure == ""
