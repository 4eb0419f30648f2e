"""The flight logic of one vehicle: arming, modes, takeoff, land, hold, offboard/guided.

It sits between MAVLink (``vehicles.vehicle``) and the model (``vehicles.dynamics.model``): commands and
setpoints come in as method calls, ``update`` turns the current mode into a velocity reference,
and what a real autopilot would announce is queued as STATUSTEXT. It reads no clock: every call
gets the simulated time, so the same code runs on the wall clock and in lockstep.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from contracts import portable
from contracts.units import NS
from vehicles.autopilot import guidance
from vehicles.autopilot.failsafes import Failsafes
from vehicles.autopilot.mission_mode import MissionMode
from vehicles.autopilot.personas import Failsafe, Mode, Persona
from vehicles.autopilot.settings import AutopilotSettings
from vehicles.dynamics.single import Single

ACCEPTED, DENIED, UNSUPPORTED = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_DENIED, mavlink.MAV_RESULT_UNSUPPORTED
ON_GROUND_ONLY_MODE = frozenset({Mode.TAKEOFF, Mode.RTL, Mode.MISSION})
"""The automatic modes that, asked for while disarmed, are only taken (nothing flies until the
arming); OFFBOARD too is taken then without its setpoint stream (its arming checks for it)."""
PREARM_TEXTS = {
    "px4": {
        "estimator": "Arming denied: no position estimate",
        "battery": "Arming denied: battery low",
        "mass": "Arming denied: too heavy to fly",
    },
    "ardupilot": {
        "estimator": "Arm: Need Position Estimate",
        "battery": "Arm: Battery 1 below minimum arming capacity",
        "mass": "Arm: too heavy to fly",
    },
}
"""Each persona's words for each failed pre-arm check."""


@dataclass(frozen=True)
class Setpoint:
    """A validated SET_POSITION_TARGET_LOCAL_NED, already in the local NED frame.

    ``position``/``velocity`` are None when ignored; ``yaw``/``yaw_rate`` None when ignored.
    """

    position: tuple[float, float, float] | None
    velocity: tuple[float, float, float] | None
    yaw: float | None
    yaw_rate: float | None
    frame: int
    type_mask: int


@dataclass(frozen=True)
class Reference:
    """What the autopilot asks of the model for the next period."""

    velocity_ned: np.ndarray
    """(3,) m/s."""
    yaw: float
    """Heading reference, rad, or NaN to use ``yaw_rate``."""
    yaw_rate: float


class Autopilot:
    """Modes and rules of one vehicle, over its model (``Single``)."""

    def __init__(self, model: Single, persona: Persona, settings: AutopilotSettings | None = None) -> None:
        self.model = model
        self.persona = persona
        self.settings = settings if settings is not None else AutopilotSettings()
        self.now_ns = 0
        self.armed = False
        self.mode = Mode.HOLD
        self.messages: deque[tuple[int, str]] = deque(maxlen=64)
        self._flight_time_ns = 0
        self._touchdown_ns: int | None = None
        self._hold_target = np.zeros(3)
        self._hold_yaw = 0.0
        self._taking_off = False
        """A takeoff is climbing to ``_hold_target`` (PX4: in AUTO.TAKEOFF; ArduPilot: in GUIDED)."""
        self._setpoint: Setpoint | None = None
        self._last_setpoint_ns: int | None = None
        self.setpoints_ignored = 0
        """Setpoints ArduCopter ignores outside GUIDED (silently, as it does)."""
        self._guided_stopped = False
        self.has_flown = False
        self.mission = MissionMode(self)
        self.home_ne: tuple[float, float] = (0.0, 0.0)
        """Home (local north, east, m): the vehicle's start, then wherever it is armed, as both
        firmwares set it (the return goes there, the circle fence is about it, HOME_POSITION
        says it)."""
        self.rally_points: tuple[tuple[float, float], ...] = ()
        """The uploaded rally points (local north, east): a return goes to the nearest of them and home."""
        self._auto_xy = (0.0, 0.0)
        """The last horizontal reference of ``goto``: where its acceleration limit starts."""
        self._auto_ns: int | None = None
        self.failsafes = Failsafes(self)
        self.gps_lost = False
        """The position estimate is bad (a GPS loss, ``contracts.faults``): no position telemetry,
        and after ``failsafes.POSITION_LOSS_S`` a landing without position."""
        self._blind_landing = False
        self._battery_drop_pct = 0.0
        """Charge taken by a battery fault, on top of what the flight used."""

    # ------------------------------------------------------------------ state
    @property
    def position(self) -> np.ndarray:
        return self.model.position_ned

    @property
    def yaw(self) -> float:
        return self.model.yaw

    @property
    def on_ground(self) -> bool:
        return self.model.on_ground

    @property
    def estimator_ready(self) -> bool:
        return self.now_ns >= self.settings.estimator_ready_s * NS

    @property
    def position_known(self) -> bool:
        """The position estimate is valid: the estimator has settled and GPS is not lost."""
        return self.estimator_ready and not self.gps_lost

    @property
    def battery_pct(self) -> float:
        used = self._flight_time_ns / NS / self.settings.battery_endurance_s
        return max(0.0, 100.0 * (1.0 - used) - self._battery_drop_pct)

    def drain_battery(self, remaining_pct: float) -> None:
        """A battery fault: the charge falls to ``remaining_pct`` now (if it is not lower), and
        drains on from there."""
        self._battery_drop_pct += max(0.0, self.battery_pct - remaining_pct)

    def land_without_position(self) -> None:
        """Descend where the vehicle is, holding no position (PX4's descend, ArduPilot's LAND
        without GPS)."""
        self.land()
        self._blind_landing = True

    @property
    def landed_state(self) -> int:
        if self.on_ground and not (self.armed and self.mode is Mode.TAKEOFF):
            return mavlink.MAV_LANDED_STATE_ON_GROUND
        if self.mode is Mode.TAKEOFF or (
            self._taking_off and self.persona.takeoff_needs_guided and self.mode is Mode.OFFBOARD
        ):
            return mavlink.MAV_LANDED_STATE_TAKEOFF
        if self.mode is Mode.LAND:
            return mavlink.MAV_LANDED_STATE_LANDING
        return mavlink.MAV_LANDED_STATE_IN_AIR

    @property
    def setpoint(self) -> Setpoint | None:
        return self._setpoint

    def say(self, severity: int, text: str) -> None:
        """Queue a STATUSTEXT."""
        self.messages.append((severity, text[:50]))

    # ------------------------------------------------------------------ commands
    def prearm_failure(self) -> str | None:
        """Why arming would be refused now, or None when every check passes; in the persona's
        words (ArduCopter's, "Arm: ...", as it says them on an attempt to arm; its checks are
        skipped with ARMING_CHECK 0)."""
        ardupilot = self.persona.name == "ardupilot"
        if not ardupilot or self.settings.arming_check != 0:
            failed = self._sensor_check()
            if failed:
                return PREARM_TEXTS[self.persona.name][failed]
        if ardupilot and (
            self.mode in (Mode.LAND, Mode.RTL) or (self.mode is Mode.MISSION and not self.settings.auto_options & 1)
        ):
            return f"Arm: {self.persona.mode_name(self.mode)} mode not armable"
        if self.mode in (Mode.LAND, Mode.RTL):
            return f"Arming denied: not in {self.persona.mode_name(self.mode)}"
        if self.mode is Mode.MISSION and not self.mission.flyable:
            return "Arming denied: no valid mission"
        if self.mode is Mode.OFFBOARD and not self.persona.setpoints_need_offboard_mode and not self._stream_ok():
            return "Arming denied: no offboard signal"
        return None

    def _sensor_check(self) -> str | None:
        """The first failing check of ``PREARM_TEXTS``, or None."""
        if not self.position_known:
            return "estimator"
        if self.battery_pct < self.settings.battery_min_pct:
            return "battery"
        if self.model.mass_ratio > 0.8 * self.model.params.vertical.max_thrust:
            return "mass"
        return None

    def arm(self, force: bool = False) -> tuple[int, str | None]:
        if self.armed:
            return ACCEPTED, None
        reason = None if force else self.prearm_failure()
        if reason:
            self.say(mavlink.MAV_SEVERITY_CRITICAL, reason)
            return DENIED, reason
        self.armed = True
        self.has_flown = False
        self.home_ne = (float(self.position[0]), float(self.position[1]))
        self.model.set_motors(True)
        self._hold_here()
        self.say(mavlink.MAV_SEVERITY_INFO, "Armed")
        if self.mode is Mode.MISSION and (self.persona.name == "px4" or self.settings.auto_options & 2):
            self.mission.start()
        if self.mode is Mode.TAKEOFF:  # armed in PX4's AUTO.TAKEOFF: it takes off
            self.takeoff(None)
        return ACCEPTED, None

    def disarm(self, force: bool = False) -> tuple[int, str | None]:
        if not self.armed:
            return ACCEPTED, None
        if not self.on_ground and not force:
            reason = "Disarming denied: not landed"
            self.say(mavlink.MAV_SEVERITY_CRITICAL, reason)
            return DENIED, reason
        self._disarm("Disarmed")
        return ACCEPTED, None

    def _disarm(self, text: str) -> None:
        self.armed = False
        self.model.set_motors(False)
        self._touchdown_ns = None
        self._taking_off = False
        if self.mode is Mode.MISSION:
            self.mission.touched_down()
        if self.mode in (Mode.LAND, Mode.TAKEOFF, Mode.RTL):
            self.mode = Mode.HOLD
        self.say(mavlink.MAV_SEVERITY_INFO, text)

    def set_mode(self, mode: Mode) -> tuple[int, str | None]:
        if not self.armed and mode in ON_GROUND_ONLY_MODE:
            # both firmwares take an automatic mode on the ground, disarmed, as the one to arm
            # into; arming in it is checked then (tests/conformance, "modes")
            self._enter(mode)
            return ACCEPTED, None
        if (
            mode is Mode.OFFBOARD
            and self.armed
            and not self.persona.setpoints_need_offboard_mode
            and not self._stream_ok()
        ):
            reason = "Switching to OFFBOARD denied: no setpoints"
            self.say(mavlink.MAV_SEVERITY_CRITICAL, reason)
            return DENIED, reason
        if mode is Mode.TAKEOFF:
            return self.takeoff(None)
        if mode is Mode.LAND:
            return self.land()
        if mode is Mode.RTL:
            return self.return_to_launch()
        if mode is Mode.MISSION:
            return self._enter_mission()
        if mode is Mode.OFFBOARD:
            self._guided_stopped = self._setpoint is None
        if mode is Mode.HOLD or mode is Mode.OFFBOARD:
            self._hold_here()
        self._enter(mode)
        return ACCEPTED, None

    def _enter(self, mode: Mode) -> None:
        if mode is not self.mode:
            self._blind_landing = False
            if self.mode is Mode.MISSION:
                self.mission.stop()
            self.mode = mode
            if self.persona.name == "px4":  # ArduCopter changes mode without a word
                self.say(mavlink.MAV_SEVERITY_INFO, f"Mode {self.persona.mode_name(mode)}")

    def _enter_mission(self) -> tuple[int, str | None]:
        if not self.mission.flyable:
            reason = f"Mode {self.persona.mode_name(Mode.MISSION)} denied: no mission"
            self.say(mavlink.MAV_SEVERITY_CRITICAL, reason)
            return DENIED, reason
        was = self.mode
        self._enter(Mode.MISSION)
        flying = self.armed and not self.on_ground
        if was is not Mode.MISSION and (flying or (self.armed and self.persona.name == "px4")):
            self.mission.start()
        return ACCEPTED, None

    def start_mission(self, first: int | None) -> tuple[int, str | None]:
        """MAV_CMD_MISSION_START: the mission mode, flying from ``first`` (None: the current item)."""
        if not self.armed:
            reason = "Mission start denied: disarmed"
        elif not self.mission.flyable:
            reason = "Mission start denied: no mission"
        else:
            reason = None
        if reason:
            self.say(mavlink.MAV_SEVERITY_CRITICAL, reason)
            return DENIED, reason
        self._enter(Mode.MISSION)
        if not self.mission.start(first):
            return DENIED, "Mission start denied: no such item"
        return ACCEPTED, None

    def takeoff(self, altitude_rel_m: float | None) -> tuple[int, str | None]:
        """Climb to ``altitude_rel_m`` above home (None: the default height) and hold."""
        if not self.armed:
            reason = "Takeoff denied: disarmed"
        elif self.persona.takeoff_needs_guided and self.mode is not Mode.OFFBOARD:
            reason = "Takeoff denied: not in GUIDED"
        elif (
            not self.on_ground
            and self.landed_state != mavlink.MAV_LANDED_STATE_ON_GROUND
            and self.persona.takeoff_needs_guided
        ):
            reason = "Takeoff denied: already flying"
        else:
            reason = None
        alt = (
            self.settings.takeoff_alt_m
            if altitude_rel_m is None or not math.isfinite(altitude_rel_m)
            else altitude_rel_m
        )
        if reason is None and not 0.5 <= alt <= 500.0:
            reason = "Takeoff denied: bad altitude"
        if reason:
            self.say(mavlink.MAV_SEVERITY_CRITICAL, reason)
            return DENIED, reason
        self._taking_off = True
        self._hold_here()
        self._hold_target[2] = -alt
        if not self.persona.takeoff_needs_guided:
            self._enter(Mode.TAKEOFF)
        self.say(mavlink.MAV_SEVERITY_INFO, f"Takeoff to {alt:.1f} m")
        return ACCEPTED, None

    def land(self) -> tuple[int, str | None]:
        self._hold_here()
        self._enter(Mode.LAND)
        return ACCEPTED, None

    def return_to_launch(self) -> tuple[int, str | None]:
        if not self.armed or self.on_ground:
            reason = "RTL denied: not flying"
            self.say(mavlink.MAV_SEVERITY_CRITICAL, reason)
            return DENIED, reason
        north, east = self._return_point()
        self._hold_target = np.array([north, east, -self._return_height(north, east)])
        self._enter(Mode.RTL)
        return ACCEPTED, None

    def _return_height(self, north: float, east: float) -> float:
        """How high above home the return flies: each firmware's RTL_ALT lowered by its cone."""
        height = -float(self.position[2])
        distance = portable.hypot(float(self.position[0]) - north, float(self.position[1]) - east)
        if self.persona.name == "px4":
            return guidance.px4_return_height(distance, height, self.settings)
        return guidance.ardupilot_return_height(distance, height, self.settings)

    def _return_point(self) -> tuple[float, float]:
        """Home or the nearest rally point (both firmwares' default return)."""
        here = self.position
        best = self.home_ne
        best_d = portable.hypot(float(here[0]) - best[0], float(here[1]) - best[1])
        for north, east in self.rally_points:
            d = portable.hypot(float(here[0]) - north, float(here[1]) - east)
            if d < best_d:
                best, best_d = (north, east), d
        return best

    def reposition(self, target_ned: np.ndarray) -> tuple[int, str | None]:
        """Go to a point and hold there (DO_REPOSITION)."""
        if not self.armed or self.on_ground:
            return DENIED, "Reposition denied: not flying"
        self._hold_target = np.array(target_ned, dtype=np.float64)
        self._enter(Mode.HOLD)
        return ACCEPTED, None

    def offer_setpoint(self, sp: Setpoint) -> str | None:
        """Take a validated setpoint; returns why it is refused (said as a STATUSTEXT), or None:
        taken, or ignored without a word outside GUIDED, as ArduCopter does (counted in
        ``setpoints_ignored``)."""
        if self.persona.setpoints_need_offboard_mode and self.mode is not Mode.OFFBOARD:
            self.setpoints_ignored += 1
            return None
        if self.persona.takeoff_needs_guided and self._taking_off:
            return "setpoint ignored: takeoff in progress"
        self._setpoint = sp
        self._last_setpoint_ns = self.now_ns
        self._guided_stopped = False
        return None

    def _stream_ok(self) -> bool:
        """PX4's offboard signal check: the newest setpoint is younger than COM_OF_LOSS_T."""
        last = self._last_setpoint_ns
        return last is not None and self.now_ns - last <= self.settings.offboard_loss_s * NS

    def _hold_here(self) -> None:
        self._hold_target = self.position.copy()
        self._hold_yaw = self.yaw

    # ------------------------------------------------------------------ update
    def update(self, now_ns: int) -> Reference:
        """Advance the rules to ``now_ns`` and return the reference for the next period."""
        if self.armed:
            self._flight_time_ns += max(0, now_ns - self.now_ns)
        self.now_ns = now_ns
        if self.armed:
            self._check_ground()
            self._check_setpoint_loss()
            self.failsafes.check()
        return self._reference()

    def _check_ground(self) -> None:
        s = self.settings
        if not self.on_ground:
            self.has_flown = True
            self._touchdown_ns = None
            return
        if self._touchdown_ns is None:
            self._touchdown_ns = self.now_ns
        rested = (self.now_ns - self._touchdown_ns) / NS
        landing = self.mode in (Mode.LAND, Mode.NO_PILOT_POSCTL) or (
            self.has_flown and (self.mode is Mode.RTL or (self.mode is Mode.MISSION and self.mission.landing))
        )
        if landing:
            if 0 <= s.disarm_after_land_s <= rested:
                self._disarm("Landing detected, disarmed")
        elif not self._taking_off and not self.has_flown and 0 < s.disarm_preflight_s <= rested:
            self._disarm("Disarmed: no takeoff")

    def _check_setpoint_loss(self) -> None:
        if self.mode is not Mode.OFFBOARD or self._last_setpoint_ns is None:
            return
        age = (self.now_ns - self._last_setpoint_ns) / NS
        if not self.persona.setpoints_need_offboard_mode and age > self.settings.offboard_loss_s:
            self._hold_here()
            response = self.persona.offboard_loss_response(self.settings)
            if response is Failsafe.POSCTL:
                self.say(mavlink.MAV_SEVERITY_WARNING, "Failsafe: offboard signal lost, position mode")
                self.failsafe(response)
                return
            self._enter(Mode.HOLD)
            self.say(mavlink.MAV_SEVERITY_WARNING, "Failsafe: offboard signal lost, holding")
            if response is not None:
                self.failsafes.later(response)
        elif (
            self.persona.setpoints_need_offboard_mode
            and age > self.settings.guided_timeout_s
            and not self._guided_stopped
            and self._setpoint is not None
            and self._setpoint.velocity
        ):
            self._guided_stopped = True
            self._hold_here()

    def _reference(self) -> Reference:
        if not self.armed:
            return Reference(np.zeros(3), math.nan, 0.0)
        flying_mission = self.mode is Mode.MISSION and self.mission.running
        px4_offboard = self.mode is Mode.OFFBOARD and not self.persona.takeoff_needs_guided  # lifts off on setpoints
        if self.on_ground and not self._taking_off and not px4_offboard and not flying_mission:
            self._auto_ns = None
            return Reference(np.array([0.0, 0.0, 0.5]), math.nan, 0.0)  # ground idle: stay down
        if self.mode is Mode.LAND:
            return Reference(self.descend(self._hold_target), self._hold_yaw, 0.0)
        if self.mode is Mode.NO_PILOT_POSCTL:
            return Reference(self._no_pilot_descent(), self._hold_yaw, 0.0)
        if self.mode is Mode.RTL:
            return Reference(self._rtl(), self._hold_yaw, 0.0)
        if self.mode is Mode.MISSION:
            return Reference(self.mission.velocity(), self._hold_yaw, 0.0)
        self._auto_ns = None
        if self._taking_off:
            return self._takeoff_reference()
        if self.mode is Mode.OFFBOARD and self._setpoint is not None and not self._guided_stopped:
            return self._setpoint_reference(self._setpoint)
        return self._hold(self._hold_target)

    def _hold(self, target: np.ndarray, feedforward: np.ndarray | None = None, yaw: float | None = None) -> Reference:
        s = self.settings
        err = target - self.position
        v = np.array([s.position_gain * err[0], s.position_gain * err[1], s.altitude_gain * err[2]])
        if feedforward is not None:
            v += feedforward
        return Reference(v, self._hold_yaw if yaw is None else yaw, 0.0)

    def goto(self, point: np.ndarray, speed: float) -> np.ndarray:
        """Velocity reference (3,) toward ``point`` (local NED) at up to ``speed`` horizontally,
        within the persona's acceleration, climb and descent (``vehicles.autopilot.guidance``)."""
        if self._auto_ns is None:
            velocity = self.model.velocity_ned
            self._auto_xy, dt = (float(velocity[0]), float(velocity[1])), 0.0
        else:
            dt = (self.now_ns - self._auto_ns) / NS
        self._auto_ns = self.now_ns
        v = guidance.toward(self.position, point, speed, self.settings, self._auto_xy, dt)
        self._auto_xy = (float(v[0]), float(v[1]))
        return v

    def descend(self, point: np.ndarray) -> np.ndarray:
        """Velocity reference (3,) of a landing above ``point``'s north and east; without a
        position estimate, straight down from where it is."""
        if self._blind_landing and self.mode is Mode.LAND:
            v = np.zeros(3)
        else:
            v = self._hold(np.asarray(point, dtype=np.float64)).velocity_ned
        v[2] = guidance.descent_rate(-float(self.position[2]), self.settings)
        self._auto_ns = None
        return v

    def _no_pilot_descent(self) -> np.ndarray:
        """PX4's emergency descent (FlightTaskDescend, where POSCTL has no sticks): down at
        MPC_LAND_SPEED whatever the height; level, so the persona holds where it was."""
        v = self._hold(self._hold_target).velocity_ned
        v[2] = self.settings.land_speed
        self._auto_ns = None
        return v

    def _takeoff_reference(self) -> Reference:
        ref = self._hold(self._hold_target)
        ref.velocity_ned[2] = max(ref.velocity_ned[2], -self.settings.takeoff_speed)
        if abs(self.position[2] - self._hold_target[2]) < 0.1:
            self._taking_off = False
            self.say(mavlink.MAV_SEVERITY_INFO, "Takeoff complete")
            if self.mode is Mode.TAKEOFF:
                self._enter(Mode.HOLD)
        return ref

    def _rtl(self) -> np.ndarray:
        """Climb to the return height where the vehicle is, fly back at cruise speed, land."""
        pos, target = self.position, self._hold_target
        if portable.hypot(float(pos[0] - target[0]), float(pos[1] - target[1])) < 0.5:
            return self.descend(target)
        if pos[2] > target[2] + 0.5:
            return self.goto(np.array([pos[0], pos[1], target[2]]), 0.0)
        return self.goto(target, self.settings.cruise_speed)

    def failsafe(self, response: Failsafe) -> None:
        """Carry out a failsafe's response in flight (``vehicles.autopilot.failsafes``)."""
        if response is Failsafe.HOLD:
            self.set_mode(Mode.HOLD)
        elif response is Failsafe.RTL:
            self.return_to_launch()
        elif response is Failsafe.LAND:
            self.land()
        elif response is Failsafe.TERMINATE:
            self.terminate()
        elif response is Failsafe.POSCTL:
            self._hold_here()
            self._enter(Mode.NO_PILOT_POSCTL)

    def terminate(self) -> None:
        """Flight termination: the motors stop, wherever the vehicle is."""
        if self.armed:
            self._disarm("Flight termination")

    def disarm_now(self, text: str) -> None:
        """Disarm at once, saying ``text`` (a failsafe on the ground)."""
        if self.armed:
            self._disarm(text)

    def _setpoint_reference(self, sp: Setpoint) -> Reference:
        yaw = math.nan if sp.yaw is None else sp.yaw
        rate = 0.0 if sp.yaw_rate is None else sp.yaw_rate
        if sp.yaw is None and sp.yaw_rate is None:
            yaw = self._hold_yaw
        if sp.position is not None:
            ff = None if sp.velocity is None else np.asarray(sp.velocity)
            ref = self._hold(np.asarray(sp.position), ff, yaw)
            return Reference(ref.velocity_ned, yaw, rate)
        if sp.yaw_rate is not None:
            self._hold_yaw = self.yaw
        return Reference(self._avoid_fence(np.asarray(sp.velocity, dtype=np.float64)), yaw, rate)

    def _avoid_fence(self, velocity: np.ndarray) -> np.ndarray:
        """ArduCopter stops a GUIDED velocity FENCE_MARGIN inside its circle fence (AVOID_ENABLE
        bit 1), until the fence is breached; PX4 has no such avoidance."""
        s = self.settings
        if (
            self.persona.name != "ardupilot"
            or not s.avoid_options & 1
            or not (s.fence_enabled and s.fence_types & 2 and s.fence_radius_m > 0)
            or self.failsafes.breach is not None
        ):
            return velocity
        offset = (float(self.position[0]) - self.home_ne[0], float(self.position[1]) - self.home_ne[1])
        return guidance.avoid_circle_fence(velocity, offset, s.fence_radius_m, s.fence_margin_m, s)

    def apply_settings(self, **changes: Any) -> None:
        """Replace settings by name: each value of its field's type (``AutopilotSettings``)."""
        self.settings = replace(self.settings, **changes)


def setpoint_to_ned(
    frame: int, position: np.ndarray | None, velocity: np.ndarray | None, here: np.ndarray, yaw: float
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Express a setpoint given in ``frame`` in the local NED frame."""
    c, s = portable.cos(float(yaw)), portable.sin(float(yaw))

    def rotate(v: np.ndarray) -> np.ndarray:
        return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]])

    body = frame in (mavlink.MAV_FRAME_BODY_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED)
    offset = frame in (mavlink.MAV_FRAME_LOCAL_OFFSET_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED)
    vel = None if velocity is None else (rotate(velocity) if body else velocity)
    pos = position
    if position is not None:
        pos = rotate(position) if frame == mavlink.MAV_FRAME_BODY_OFFSET_NED else position
        if offset:
            pos = here + pos
    return pos, vel


__all__ = ["Autopilot", "AutopilotSettings", "Reference", "Setpoint", "setpoint_to_ned"]
