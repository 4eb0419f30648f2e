"""The flight logic of one vehicle: arming, modes, takeoff, land, hold, offboard/guided.

It sits between MAVLink (``vehicles.vehicle``) and the model (``vehicles.model``): commands and
setpoints come in as method calls, ``update`` turns the current mode into a velocity reference,
and what a real autopilot would announce is queued as STATUSTEXT. It reads no clock: every call
gets the simulated time, so the same code runs on the wall clock and in lockstep.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, replace

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from contracts import portable
from contracts.units import NS
from vehicles.personas import Mode, Persona
from vehicles.single import Single

ACCEPTED, DENIED, UNSUPPORTED = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_DENIED, mavlink.MAV_RESULT_UNSUPPORTED


@dataclass(frozen=True)
class AutopilotSettings:
    """Autopilot behaviour; each field is also a parameter (``vehicles.mavlink_params``)."""

    takeoff_alt_m: float = 2.5
    """Default takeoff height above home (PX4 MIS_TAKEOFF_ALT)."""
    takeoff_speed: float = 1.5
    """Climb rate of a takeoff, m/s (PX4 MPC_TKO_SPEED)."""
    land_speed: float = 0.7
    """Descent rate of a landing, m/s (PX4 MPC_LAND_SPEED)."""
    offboard_loss_s: float = 1.0
    """PX4: setpoint stream loss after which OFFBOARD is left for hold (COM_OF_LOSS_T)."""
    guided_timeout_s: float = 3.0
    """ArduPilot: GUIDED velocity control stops after this long without a setpoint."""
    disarm_preflight_s: float = 10.0
    """Armed on the ground without taking off for this long -> disarm (COM_DISARM_PRFLT)."""
    position_gain: float = 0.95
    """Position hold P gain, 1/s (PX4 MPC_XY_P)."""
    altitude_gain: float = 1.0
    """Altitude hold P gain, 1/s (PX4 MPC_Z_P)."""
    rtl_alt_m: float = 10.0
    """Lowest height of a return to launch."""
    estimator_ready_s: float = 1.0
    """Simulated time after boot until the position estimate (and home) is valid."""
    battery_endurance_s: float = 1200.0
    """Flight time from full to empty battery."""
    battery_min_pct: float = 15.0
    """Arming is refused below this charge."""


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
        self._guided_stopped = False
        self.has_flown = False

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
    def battery_pct(self) -> float:
        used = self._flight_time_ns / NS / self.settings.battery_endurance_s
        return max(0.0, 100.0 * (1.0 - used))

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
        """Why arming would be refused now, or None when every check passes."""
        if not self.estimator_ready:
            return "Arming denied: no position estimate"
        if self.battery_pct < self.settings.battery_min_pct:
            return "Arming denied: battery low"
        if self.model.mass_ratio > 0.8 * self.model.params.vertical.max_thrust:
            return "Arming denied: too heavy to fly"
        if self.mode in (Mode.LAND, Mode.RTL):
            return f"Arming denied: not in {self.persona.mode_name(self.mode)}"
        if self.mode is Mode.OFFBOARD and not self.persona.setpoints_need_offboard_mode and not self._stream_ok():
            return "Arming denied: no offboard signal"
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
        self.model.set_motors(True)
        self._hold_here()
        self.say(mavlink.MAV_SEVERITY_INFO, "Armed")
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
        if self.mode in (Mode.LAND, Mode.TAKEOFF, Mode.RTL):
            self.mode = Mode.HOLD
        self.say(mavlink.MAV_SEVERITY_INFO, text)

    def set_mode(self, mode: Mode) -> tuple[int, str | None]:
        if mode is Mode.OFFBOARD and not self.persona.setpoints_need_offboard_mode and not self._stream_ok():
            reason = "Switching to OFFBOARD denied: no setpoints"
            self.say(mavlink.MAV_SEVERITY_CRITICAL, reason)
            return DENIED, reason
        if mode is Mode.TAKEOFF:
            return self.takeoff(None)
        if mode is Mode.LAND:
            return self.land()
        if mode is Mode.RTL:
            return self.return_to_launch()
        if mode is Mode.OFFBOARD:
            self._guided_stopped = self._setpoint is None
        if mode is Mode.HOLD or mode is Mode.OFFBOARD:
            self._hold_here()
        self._enter(mode)
        return ACCEPTED, None

    def _enter(self, mode: Mode) -> None:
        if mode is not self.mode:
            self.mode = mode
            self.say(mavlink.MAV_SEVERITY_INFO, f"Mode {self.persona.mode_name(mode)}")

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
        self._hold_target = np.array([0.0, 0.0, min(self.position[2], -self.settings.rtl_alt_m)])
        self._enter(Mode.RTL)
        return ACCEPTED, None

    def reposition(self, target_ned: np.ndarray) -> tuple[int, str | None]:
        """Go to a point and hold there (DO_REPOSITION)."""
        if not self.armed or self.on_ground:
            return DENIED, "Reposition denied: not flying"
        self._hold_target = np.array(target_ned, dtype=np.float64)
        self._enter(Mode.HOLD)
        return ACCEPTED, None

    def offer_setpoint(self, sp: Setpoint) -> str | None:
        """Take a validated setpoint; returns why it is ignored, or None."""
        if self.persona.setpoints_need_offboard_mode and self.mode is not Mode.OFFBOARD:
            return "setpoint ignored: not in GUIDED"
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
        if self.mode is Mode.LAND or (self.mode is Mode.RTL and self.has_flown):
            if rested >= self.persona.disarm_after_land_s:
                self._disarm("Landing detected, disarmed")
        elif not self._taking_off and not self.has_flown and rested >= s.disarm_preflight_s:
            self._disarm("Disarmed: no takeoff")

    def _check_setpoint_loss(self) -> None:
        if self.mode is not Mode.OFFBOARD or self._last_setpoint_ns is None:
            return
        age = (self.now_ns - self._last_setpoint_ns) / NS
        if not self.persona.setpoints_need_offboard_mode and age > self.settings.offboard_loss_s:
            self._hold_here()
            self._enter(Mode.HOLD)
            self.say(mavlink.MAV_SEVERITY_WARNING, "Failsafe: offboard signal lost, holding")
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
        if self.on_ground and not self._taking_off and self.mode is not Mode.OFFBOARD:
            return Reference(np.array([0.0, 0.0, 0.5]), math.nan, 0.0)  # ground idle: stay down
        if self.mode is Mode.LAND:
            return self._hold_xy(self.settings.land_speed)
        if self.mode is Mode.RTL:
            return self._rtl()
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

    def _hold_xy(self, descent: float) -> Reference:
        ref = self._hold(self._hold_target)
        ref.velocity_ned[2] = descent
        return ref

    def _takeoff_reference(self) -> Reference:
        ref = self._hold(self._hold_target)
        ref.velocity_ned[2] = max(ref.velocity_ned[2], -self.settings.takeoff_speed)
        if abs(self.position[2] - self._hold_target[2]) < 0.1:
            self._taking_off = False
            self.say(mavlink.MAV_SEVERITY_INFO, "Takeoff complete")
            if self.mode is Mode.TAKEOFF:
                self._enter(Mode.HOLD)
        return ref

    def _rtl(self) -> Reference:
        pos = self.position
        above = pos[2] <= self._hold_target[2] + 0.5
        home_xy = portable.hypot(float(pos[0]), float(pos[1])) < 0.5
        if home_xy:
            self._hold_target[:2] = 0.0
            ref = self._hold_xy(self.settings.land_speed)
            return ref
        target = self._hold_target.copy()
        if not above:
            target[:2] = pos[:2]
        return self._hold(target)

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
        return Reference(np.asarray(sp.velocity, dtype=np.float64), yaw, rate)

    def apply_settings(self, **changes: float) -> None:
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
