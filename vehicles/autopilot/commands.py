"""COMMAND_LONG / COMMAND_INT: what each command does and what its COMMAND_ACK says."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Protocol

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from contracts.geo import Home
from vehicles.autopilot.flight import ACCEPTED, DENIED, UNSUPPORTED, Autopilot
from vehicles.autopilot.missions import MissionServer
from vehicles.autopilot.personas import Mode
from vehicles.autopilot.telemetry import DEFAULT_RATES_HZ, Schedule, Telemetry
from vehicles.dynamics.single import Single
from vehicles.mavlink.link import MavlinkLink

M = mavlink
Params = tuple[float, float, float, float, float, float, float]
FORCE_MAGIC = 21196
MAX_INTERVAL_US = 100_000_000
"""SET_MESSAGE_INTERVAL: the longest interval accepted (100 s); MESSAGE_INTERVAL's int32 holds it."""
GLOBAL_FRAMES = (
    M.MAV_FRAME_GLOBAL,
    M.MAV_FRAME_GLOBAL_INT,
    M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
)
"""COMMAND_INT frames DO_REPOSITION takes (latitude and longitude in 1e-7 degrees), as PX4's."""
MAX_ALTITUDE_M = 1000.0
"""DO_REPOSITION: the highest target accepted, m above home."""
MAX_REPOSITION_M = 10_000.0
"""DO_REPOSITION: the farthest target accepted, m from home."""


class CommandTarget(Protocol):
    """What a command reaches of the vehicle that runs it (``vehicles.vehicle.Vehicle``)."""

    autopilot: Autopilot
    model: Single
    link: MavlinkLink
    telemetry: Telemetry
    schedule: Schedule
    missions: MissionServer

    @property
    def home(self) -> Home: ...

    def warn(self, text: str, severity: int = M.MAV_SEVERITY_WARNING) -> None: ...


class CommandHandler:
    """Runs one command for a vehicle and returns its MAV_RESULT."""

    def __init__(self, vehicle: CommandTarget) -> None:
        self.v = vehicle
        self._table: dict[int, Callable[[Params, mavlink.MAVLink_message, int | None], int]] = {
            M.MAV_CMD_COMPONENT_ARM_DISARM: self._arm_disarm,
            M.MAV_CMD_NAV_TAKEOFF: self._takeoff,
            M.MAV_CMD_NAV_LAND: lambda p, m, f: self.v.autopilot.land()[0],
            M.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda p, m, f: self.v.autopilot.return_to_launch()[0],
            M.MAV_CMD_NAV_LOITER_UNLIM: lambda p, m, f: self.v.autopilot.set_mode(Mode.HOLD)[0],
            M.MAV_CMD_DO_SET_MODE: self._set_mode,
            M.MAV_CMD_DO_REPOSITION: self._reposition,
            M.MAV_CMD_SET_MESSAGE_INTERVAL: self._set_interval,
            M.MAV_CMD_GET_MESSAGE_INTERVAL: self._get_interval,
            M.MAV_CMD_REQUEST_MESSAGE: self._request_message,
            M.MAV_CMD_DO_GRIPPER: self._gripper,
            M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: lambda p, m, f: self._request_message(
                (M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0), m, f
            ),
            M.MAV_CMD_GET_HOME_POSITION: lambda p, m, f: self._request_message(  # deprecated; MAVProxy sends it
                (M.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0), m, f
            ),
            M.MAV_CMD_MISSION_START: self._mission_start,
            M.MAV_CMD_DO_SET_MISSION_CURRENT: self._set_mission_current,
            M.MAV_CMD_DO_FENCE_ENABLE: self._fence_enable,
            M.MAV_CMD_DO_FLIGHTTERMINATION: self._terminate,
        }
        self._pending: list[mavlink.MAVLink_message] = []

    def run(self, command: int, params: Params, msg: mavlink.MAVLink_message, frame: int | None) -> int:
        handler = self._table.get(command)
        if handler is None:
            self.v.warn(f"command {command} unsupported", M.MAV_SEVERITY_INFO)
            return UNSUPPORTED
        return handler(params, msg, frame)

    def after_ack(self) -> list[mavlink.MAVLink_message]:
        """Messages a command asked for, to send after its ACK (REQUEST_MESSAGE)."""
        out, self._pending = self._pending, []
        return out

    def _arm_disarm(self, p: Params, msg: mavlink.MAVLink_message, frame: int | None) -> int:
        force = int(p[1]) == FORCE_MAGIC if math.isfinite(p[1]) else False
        if p[0] == 1.0:
            result = self.v.autopilot.arm(force)[0]
            return self.v.autopilot.persona.arm_refused if result == DENIED else result
        if p[0] == 0.0:
            return self.v.autopilot.disarm(force)[0]
        self.v.warn("ARM_DISARM: param1 must be 0 or 1")
        return DENIED

    def _takeoff(self, p: Params, msg: mavlink.MAVLink_message, frame: int | None) -> int:
        ap = self.v.autopilot
        if ap.persona.name == "px4":
            return ap.takeoff(self._px4_takeoff_altitude(p[6]))[0]
        return self._ardupilot_takeoff(p[6])

    def _ardupilot_takeoff(self, above_home_m: float) -> int:
        """ArduCopter's NAV_TAKEOFF: param7 is above home; whatever its do_user_takeoff refuses
        (disarmed, not GUIDED, flying, or not upward: not a number, or not above the vehicle) is
        FAILED, not DENIED."""
        ap = self.v.autopilot
        if not (math.isfinite(above_home_m) and above_home_m > -float(ap.position[2])):
            self.v.warn("Takeoff failed: altitude not above the vehicle")
            return M.MAV_RESULT_FAILED
        result = ap.takeoff(above_home_m)[0]
        return M.MAV_RESULT_FAILED if result == DENIED else result

    def _px4_takeoff_altitude(self, amsl_m: float) -> float:
        """PX4's rule (Navigator's Takeoff::set_takeoff_position): param7 is AMSL; a request below
        home + MIS_TAKEOFF_ALT is raised to it, with a critical "Using minimum takeoff altitude"
        when 10 cm or more below; none (NaN) takes it, with the same text as info."""
        minimum = self.v.autopilot.settings.takeoff_alt_m
        text = f"Using minimum takeoff altitude: {minimum:.2f} m"
        if not math.isfinite(amsl_m):
            self.v.warn(text, M.MAV_SEVERITY_INFO)
            return minimum
        above_home = amsl_m - self.v.home.alt_m
        if above_home < minimum - 0.1:
            self.v.warn(text, M.MAV_SEVERITY_CRITICAL)
        return max(above_home, minimum)

    def _gripper(self, p: Params, msg: mavlink.MAVLink_message, frame: int | None) -> int:
        """DO_GRIPPER: release (param2 = GRIPPER_ACTION_RELEASE) drops the payload; the emulated
        vehicle cannot pick one up (grab is unsupported)."""
        if p[1] != M.GRIPPER_ACTION_RELEASE:
            return UNSUPPORTED
        model = self.v.model
        if model.payload_kg > 0:
            model.set_payload(0.0)
            self.v.autopilot.say(M.MAV_SEVERITY_INFO, "Gripper released the payload")
        return ACCEPTED

    def _set_mode(self, p: Params, msg: mavlink.MAVLink_message, frame: int | None) -> int:
        if not math.isfinite(p[0]) or not int(p[0]) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            self.v.warn("DO_SET_MODE: only custom modes are supported")
            return UNSUPPORTED
        main = int(p[1]) if math.isfinite(p[1]) else -1
        sub = int(p[2]) if math.isfinite(p[2]) else 0
        mode = self.v.autopilot.persona.mode_from_custom(main, sub)
        if mode is None:
            self.v.warn(f"mode {main}/{sub} unsupported")
            return UNSUPPORTED
        return self.v.autopilot.set_mode(mode)[0]

    def _reposition(self, p: Params, msg: mavlink.MAVLink_message, frame: int | None) -> int:
        if frame is not None and frame not in GLOBAL_FRAMES:
            self.v.warn(f"DO_REPOSITION: frame {frame} unsupported (global frames only)")
            return UNSUPPORTED
        ap, home = self.v.autopilot, self.v.home
        here = ap.position
        lat_here, lon_here, alt_here = home.to_global(*here)
        scale = 1e-7 if frame is not None else 1.0
        lat = p[4] * scale if math.isfinite(p[4]) and p[4] != 0 else lat_here
        lon = p[5] * scale if math.isfinite(p[5]) and p[5] != 0 else lon_here
        alt = p[6] if math.isfinite(p[6]) else alt_here
        if frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT) and math.isfinite(p[6]):
            alt = p[6] + home.alt_m
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            return DENIED
        target = np.array(home.to_local(lat, lon, alt))
        if not (
            np.all(np.isfinite(target))
            and -target[2] <= MAX_ALTITUDE_M
            and target[2] <= 0.0
            and math.sqrt(target[0] ** 2 + target[1] ** 2) <= MAX_REPOSITION_M
        ):
            self.v.warn("DO_REPOSITION: target out of range")
            return DENIED
        return ap.reposition(target)[0]

    def _set_interval(self, p: Params, msg: mavlink.MAVLink_message, frame: int | None) -> int:
        msg_id, interval = p[0], p[1]
        if (
            not (math.isfinite(msg_id) and math.isfinite(interval))
            or not self.v.telemetry.supports(int(msg_id))
            or int(msg_id) == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION
        ):
            return UNSUPPORTED
        msg_id = int(msg_id)
        if interval == 0:
            hz = DEFAULT_RATES_HZ.get(msg_id, 0.0)
        elif interval < 0:
            hz = 0.0
        elif interval > MAX_INTERVAL_US:
            self.v.warn(f"SET_MESSAGE_INTERVAL: {interval:g} us exceeds {MAX_INTERVAL_US} us")
            return DENIED
        else:
            hz = min(1e6 / interval, 1.0 / self.v.model.params.dt)
        if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT and hz < 1.0:
            self.v.warn("SET_MESSAGE_INTERVAL: HEARTBEAT stays at 1 Hz or more")
            return DENIED
        self.v.schedule.set_rate(msg_id, hz, self.v.autopilot.now_ns)
        return ACCEPTED

    def _get_interval(self, p: Params, msg: mavlink.MAVLink_message, frame: int | None) -> int:
        if not math.isfinite(p[0]) or not self.v.telemetry.supports(int(p[0])):
            return UNSUPPORTED
        interval = max(-1, min(self.v.schedule.interval_us(int(p[0])), MAX_INTERVAL_US))
        self._pending.append(self.v.link.mav.message_interval_encode(int(p[0]), interval))
        return ACCEPTED

    def _request_message(self, p: Params, msg: mavlink.MAVLink_message, frame: int | None) -> int:
        if not math.isfinite(p[0]):
            return DENIED
        msg_id = int(p[0])
        if not self.v.telemetry.supports(msg_id):
            return self.v.autopilot.persona.unknown_message
        self.v.telemetry.begin()
        out = self.v.telemetry.build(msg_id)
        self.v.telemetry.end()
        if out is None:
            return M.MAV_RESULT_TEMPORARILY_REJECTED
        self._pending.append(out)
        return ACCEPTED

    def _mission_start(self, p: Params, msg: mavlink.MAVLink_message, frame: int | None) -> int:
        """PX4 starts at param1's item; ArduPilot ignores the params and resumes."""
        first = None
        if self.v.autopilot.persona.name == "px4" and math.isfinite(p[0]) and p[0] >= 0:
            first = int(p[0])
        return self.v.autopilot.start_mission(first)[0]

    def _set_mission_current(self, p: Params, msg: mavlink.MAVLink_message, frame: int | None) -> int:
        if not math.isfinite(p[0]) or not self.v.missions.set_current(int(p[0])):
            self.v.warn("DO_SET_MISSION_CURRENT: no such item")
            return DENIED
        return ACCEPTED

    def _fence_enable(self, p: Params, msg: mavlink.MAVLink_message, frame: int | None) -> int:
        """DO_FENCE_ENABLE: param1 1 enables, 0 disables (ArduPilot's FENCE_ENABLE)."""
        if p[0] not in (0.0, 1.0):
            return DENIED
        self.v.autopilot.apply_settings(fence_enabled=p[0] == 1.0)
        return ACCEPTED

    def _terminate(self, p: Params, msg: mavlink.MAVLink_message, frame: int | None) -> int:
        """DO_FLIGHTTERMINATION: param1 > 0.5 stops the motors, flying or not."""
        if not (math.isfinite(p[0]) and p[0] > 0.5):
            return DENIED
        self.v.autopilot.terminate()
        return ACCEPTED
