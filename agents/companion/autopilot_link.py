"""The companion computer's side of the MAVLink link: it learns its vehicle's state from the
telemetry and takes the vehicle from the ground into velocity-controlled flight the standard way.

PX4: set the stream rates, ask for home, arm, NAV_TAKEOFF (altitude AMSL), wait until the
vehicle reports itself in the air at the altitude (EXTENDED_SYS_STATE, LOCAL_POSITION_NED),
stream setpoints, DO_SET_MODE OFFBOARD, then a velocity setpoint every decision. ArduPilot:
GUIDED first, arm, NAV_TAKEOFF (relative altitude), wait, setpoints (no mode switch: GUIDED takes
them). Commands follow the MAVLink command protocol: resent when no COMMAND_ACK comes within
``ACK_TIMEOUT_S``, retried after a refusal (arming is refused while the estimator settles).

Time is the vehicle's (``now_ns`` given by the caller: the tick in lockstep, the telemetry's
time on the wall clock), so a lockstep run is repeatable.
"""

from __future__ import annotations

import enum
import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from contracts.geo import Home
from contracts.units import NS
from vehicles.autopilot.personas import Mode, Persona, persona_of_autopilot

M = mavlink
COMPONENT_ID = M.MAV_COMP_ID_ONBOARD_COMPUTER
VELOCITY_ONLY = 0b0000_1101_1100_0111
"""type_mask 3527: use vx, vy, vz; ignore position, acceleration, yaw and yaw rate."""
ACK_TIMEOUT_S = 1.0
RETRY_AFTER_S = 0.5
MAX_ATTEMPTS = 30
ARM_ATTEMPTS = 240
"""Arming is retried for two minutes: real firmware refuses it while its pre-arm checks (EKF,
GPS, gyros) settle, which takes tens of seconds after boot."""
REPORTED_SEVERITY = M.MAV_SEVERITY_WARNING
"""STATUSTEXT at this severity or worse becomes a run event (pre-arm reasons, failsafes)."""
ALTITUDE_TOLERANCE_M = 0.5
STREAM_BEFORE_OFFBOARD = 5
"""Setpoints sent before asking for OFFBOARD (PX4 refuses the switch without a stream)."""
CLIMB_GAIN = 1.0
"""1/s: vertical speed per metre of altitude error while flying at the scenario's height."""
MAX_CLIMB = 1.0
LINK_LOSS_S = 3.0
"""The vehicle silent this long (no message at all; its time: the tick in lockstep) is a lost
link, as MAVSDK counts one (2-3 s after the last heartbeat)."""


def climb_velocity(down_m: np.ndarray | float, altitude_m: float) -> np.ndarray | float:
    """Vertical speed (NED, m/s) that holds ``altitude_m`` above home: the companion's, and the
    training environment's (the same function, so that both fly alike). A float for a float
    (the same value as ``np.clip`` gives, NaN included, without its dispatch)."""
    if isinstance(down_m, float):
        return min(max(-CLIMB_GAIN * (down_m + altitude_m), -MAX_CLIMB), MAX_CLIMB)
    return np.clip(-CLIMB_GAIN * (np.asarray(down_m) + altitude_m), -MAX_CLIMB, MAX_CLIMB)


class Phase(enum.Enum):
    CONNECTING = "connecting"
    CONFIGURING = "configuring"
    ARMING = "arming"
    TAKING_OFF = "taking_off"
    ENTERING_OFFBOARD = "entering_offboard"
    FLYING = "flying"
    YIELDED = "yielded"
    """A pilot or a ground station changed the mode while the agent flew: the agent sends no
    more setpoints (it never takes control back)."""
    FAILED = "failed"
    ENDING = "ending"
    """The agent is stopping: it puts the vehicle in a hold, then lands it or returns it home."""
    ENDED = "ended"
    LOST = "lost"
    """The vehicle's link is lost (nothing from it for LINK_LOSS_S): no setpoints, nothing heard
    of it; the phase it had comes back with the link."""


@dataclass
class _Command:
    command: int
    params: tuple[float, ...]
    sent_ns: int | None = None
    attempts: int = 0
    refused_ns: int | None = None
    max_attempts: int = MAX_ATTEMPTS


@dataclass
class OwnState:
    """What the telemetry says, in the vehicle's local NED frame (origin: home)."""

    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    time_ns: int = -1
    """Time of the newest LOCAL_POSITION_NED; -1 before the first."""
    home_ne: tuple[float, float] | None = None
    """Home in the scenario frame, from HOME_POSITION."""
    home_alt_m: float = 0.0
    armed: bool = False
    mode: Mode | None = None
    landed_state: int = M.MAV_LANDED_STATE_UNDEFINED
    """From EXTENDED_SYS_STATE: a takeoff is over when it says IN_AIR."""


class Companion:
    """Args:
    mav: the link's codec (this end's system/component ids).
    target_system: the vehicle's system id; 0: the first autopilot heard on the link (an
        external vehicle whose id the scenario does not give).
    origin: the scenario frame's origin (to place home in it).
    altitude_m: flight height above home.
    period_s: decision period; also the LOCAL_POSITION_NED interval asked for.
    max_altitude_m: above this height over home no setpoint climbs (it descends); None: no limit.
    """

    def __init__(
        self,
        mav: mavlink.MAVLink,
        target_system: int,
        origin: Home,
        altitude_m: float,
        period_s: float,
        max_altitude_m: float | None = None,
    ) -> None:
        self.mav = mav
        self.target_system = target_system
        self.origin = origin
        self.altitude_m = altitude_m
        self.period_ns = int(round(period_s * NS))
        self.phase = Phase.CONNECTING
        self.failure = ""
        self.yielded_to = ""
        """The mode someone else put the vehicle in, when the agent yielded to it."""
        self._in_offboard = False
        self.state = OwnState()
        self.persona: Persona | None = None
        self._commands: deque[_Command] = deque()
        self._asked_offboard = False
        self._streamed = 0
        self._last_heartbeat_ns: int | None = None
        self._heard_count = 0
        """Messages from the vehicle so far; ``_watch_link`` notes when the count moves."""
        self._heard = (0, -1)
        """(messages, at ns) when the count last moved."""
        self._phase_before_loss: Phase | None = None
        self.command_ne = np.zeros(2)
        """The velocity last commanded (north, east), m/s."""
        self.notes: list[tuple[str, dict]] = []
        """What the autopilot said that a run's events should show (STATUSTEXT, refusals), as
        (name, detail), until the caller takes them."""
        self._last_note: tuple[str, dict] | None = None
        self._wanted_mode: Mode | None = None
        """The mode the start-up sequence put the vehicle in (ArduPilot's GUIDED), watched until
        the take-off: firmware that resets it (ArduPilot's boot does) is asked again."""
        self.max_altitude_m = max_altitude_m
        self.altitude_limited = False
        self.arm_check: Callable[[np.ndarray], str] | None = None
        """Asked with the position in the scenario frame before arming: a reason not to arm
        (the vehicle is not where the scenario says), or "" to go on."""
        """Whether the last setpoint descended because the vehicle was above ``max_altitude_m``."""

    # ------------------------------------------------------------------ input
    def ingest(self, msg: mavlink.MAVLink_message) -> None:
        if self.target_system == 0 and _autopilot_heartbeat(msg):
            self.target_system = msg.get_srcSystem()
        if msg.get_srcSystem() != self.target_system:
            return
        self._heard_count += 1
        kind = msg.get_type()
        if kind == "LOCAL_POSITION_NED":
            s = self.state
            s.position = np.array([msg.x, msg.y, msg.z])
            s.velocity = np.array([msg.vx, msg.vy, msg.vz])
            s.time_ns = msg.time_boot_ms * 1_000_000
        elif kind == "HEARTBEAT" and msg.get_srcComponent() == M.MAV_COMP_ID_AUTOPILOT1:
            self._on_heartbeat(msg)
        elif kind == "HOME_POSITION":
            north, east, _ = self.origin.to_local(msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
            self.state.home_ne = (north, east)
            self.state.home_alt_m = msg.altitude * 1e-3
        elif kind == "EXTENDED_SYS_STATE":
            self.state.landed_state = msg.landed_state
        elif kind == "COMMAND_ACK":
            self._on_ack(msg)
        elif kind == "STATUSTEXT" and msg.severity <= REPORTED_SEVERITY:
            self._note("statustext", text=msg.text, severity=int(msg.severity))

    def _note(self, name: str, **detail: object) -> None:
        """Keep a note for the run's events, unless it repeats the previous one (an autopilot
        refusing to arm says so at every attempt)."""
        if (name, detail) != self._last_note:
            self.notes.append((name, detail))
        self._last_note = (name, detail)

    def _on_heartbeat(self, msg: mavlink.MAVLink_message) -> None:
        if self.persona is None:
            self.persona = persona_of_autopilot(msg.autopilot)
            if self.persona is None:
                self._fail(f"unknown autopilot {msg.autopilot}")
                return
        was_armed = self.state.armed
        self.state.armed = bool(msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
        self.state.mode = self.persona.mode_from_custom_mode(msg.custom_mode)
        if self.phase is Phase.FLYING:
            self._watch_mode()
        elif self.phase in (Phase.CONFIGURING, Phase.ARMING, Phase.TAKING_OFF):
            self._keep_start_up(was_armed)

    def _keep_start_up(self, was_armed: bool) -> None:
        """Before the vehicle is in the air: ask again for the mode the sequence set if the
        vehicle left it, and arm again if it disarmed (ArduPilot disarms an armed vehicle that
        does not take off within DISARM_DELAY)."""
        s, p = self.state, self.persona
        assert p is not None
        pending = {c.command for c in self._commands}
        if self._wanted_mode is not None and s.mode is not self._wanted_mode and M.MAV_CMD_DO_SET_MODE not in pending:
            self._note("mode_lost", wanted=self._wanted_mode.name, mode=s.mode.name if s.mode else "unknown")
            self._commands.appendleft(
                self._command(
                    M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, *p.set_mode_params(self._wanted_mode)
                )
            )
        if self.phase is Phase.TAKING_OFF and was_armed and not s.armed and not self._took_off():
            self._note("disarmed_before_takeoff")
            self._commands.clear()
            self._enter(Phase.ARMING)
            self._queue(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, max_attempts=ARM_ATTEMPTS)

    def _watch_mode(self) -> None:
        """Yield once the vehicle, seen in the agent's mode (OFFBOARD, ArduPilot's GUIDED), leaves
        it: someone else took over. Before it is seen there, a heartbeat may still show the mode
        of the take-off."""
        if self.state.mode is Mode.OFFBOARD:
            self._in_offboard = True
        elif self._in_offboard:
            mode = "an unknown mode" if self.state.mode is None else self.state.mode.name
            self.phase, self.yielded_to = Phase.YIELDED, mode

    def _on_ack(self, msg: mavlink.MAVLink_message) -> None:
        if msg.target_system not in (0, self.mav.srcSystem) or msg.target_component not in (0, self.mav.srcComponent):
            return  # an answer to another client of the vehicle (a ground station, MAVSDK)
        if not self._commands or self._commands[0].command != msg.command:
            return
        head = self._commands[0]
        if msg.result == M.MAV_RESULT_ACCEPTED:
            self._commands.popleft()
        elif msg.result == M.MAV_RESULT_IN_PROGRESS:
            head.sent_ns = None if head.sent_ns is None else head.sent_ns + self.period_ns
        elif msg.result == M.MAV_RESULT_UNSUPPORTED:
            self._commands.popleft()  # asking again will not help; the sequence goes on without it
            self._note("unsupported", command=int(msg.command))
        else:  # denied, temporarily rejected, failed: retried after RETRY_AFTER_S
            head.refused_ns = head.sent_ns if head.sent_ns is not None else 0

    # ------------------------------------------------------------------ output
    @property
    def flying(self) -> bool:
        return self.phase is Phase.FLYING

    def position_ne(self) -> np.ndarray | None:
        """Own position in the scenario frame, or None before home and a position are known."""
        s = self.state
        if s.home_ne is None or s.time_ns < 0:
            return None
        return np.array([s.home_ne[0] + s.position[0], s.home_ne[1] + s.position[1]])

    def end(self, on_end: str) -> None:
        """Leave the vehicle safe: a hold, then (``on_end`` ``"land"`` or ``"rtl"``) LAND or RTL.
        Nothing for a vehicle not armed, or one a pilot took over (the agent yielded to them)."""
        if self.phase in (Phase.ENDING, Phase.ENDED):
            return
        if not self.state.armed or self.phase is Phase.YIELDED or self.persona is None:
            self._enter(Phase.ENDED)
            return
        self._commands.clear()
        self._enter(Phase.ENDING)
        modes = [Mode.HOLD] + ([] if on_end == "hold" else [Mode.LAND if on_end == "land" else Mode.RTL])
        for mode in modes:
            self._queue(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, *self.persona.set_mode_params(mode))

    def release_payload(self) -> None:
        """Queue DO_GRIPPER release (the payload drop-off)."""
        self._queue(M.MAV_CMD_DO_GRIPPER, 1, M.GRIPPER_ACTION_RELEASE)

    def step(
        self, now_ns: int, velocity_ne: np.ndarray | None, setpoints: bool = True
    ) -> list[mavlink.MAVLink_message]:
        """Advance the start-up sequence and return what to send now; ``velocity_ne`` is the
        policy's command, used once flying; ``setpoints=False``: no setpoint this time (a step
        between decisions)."""
        out = self.heartbeat(now_ns)
        self._watch_link(now_ns)
        if self.phase not in (Phase.FAILED, Phase.LOST):
            self._advance(now_ns)
        if setpoints:
            out.extend(self._setpoints(velocity_ne))
        out.extend(self._command_out(now_ns))
        return out

    def _watch_link(self, now_ns: int) -> None:
        """Enter LOST when the vehicle has been silent for LINK_LOSS_S once it was heard; leave
        it, back to the phase it had, at its next message."""
        count, at = self._heard
        if self._heard_count != count:
            self._heard = (self._heard_count, now_ns)
            if self.phase is Phase.LOST and self._phase_before_loss is not None:
                self.phase, self._phase_before_loss = self._phase_before_loss, None
                self._note("link_regained")
        elif count and self.phase not in (Phase.LOST, Phase.FAILED, Phase.ENDED) and now_ns - at > LINK_LOSS_S * NS:
            self._phase_before_loss, self.phase = self.phase, Phase.LOST
            self._note("link_lost", silent_s=(now_ns - at) / NS)

    def heartbeat(self, now_ns: int) -> list[mavlink.MAVLink_message]:
        """This companion's HEARTBEAT if one is due (1 Hz), else nothing."""
        if self._last_heartbeat_ns is not None and now_ns - self._last_heartbeat_ns < NS:
            return []
        self._last_heartbeat_ns = now_ns
        return [
            self.mav.heartbeat_encode(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE)
        ]

    def _advance(self, now_ns: int) -> None:
        s, p = self.state, self.persona
        if p is None:
            return  # nothing is known of the autopilot before its first heartbeat
        if self.phase is Phase.ENDING and not self._commands:
            self._enter(Phase.ENDED)
        elif self.phase is Phase.CONNECTING:
            self._enter(Phase.CONFIGURING)
            for stream in (M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE):
                self._queue(M.MAV_CMD_SET_MESSAGE_INTERVAL, stream, self.period_ns / 1000)
            self._queue(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION)
            if p.takeoff_needs_guided:
                self._wanted_mode = Mode.OFFBOARD
                self._queue(
                    M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, *p.set_mode_params(Mode.OFFBOARD)
                )
        elif self.phase is Phase.CONFIGURING and not self._commands and s.home_ne is not None:
            if self.arm_check is not None:
                here = self.position_ne()
                refusal = "no position yet" if here is None else self.arm_check(here)
                if refusal:
                    if here is not None:
                        self._fail(refusal)
                    return
            self._enter(Phase.ARMING)
            self._queue(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, max_attempts=ARM_ATTEMPTS)
        elif self.phase is Phase.ARMING and not self._commands:
            self._enter(Phase.TAKING_OFF)
            alt = self.altitude_m + (s.home_alt_m if p.name == "px4" else 0.0)  # PX4: AMSL, ArduPilot: relative
            self._queue(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, alt)
        elif self.phase is Phase.TAKING_OFF and not self._commands and self._took_off():
            self._wanted_mode = None
            self._enter(Phase.ENTERING_OFFBOARD)
            if p.setpoints_need_offboard_mode:
                self._enter(Phase.FLYING)  # GUIDED already takes setpoints
                self._queue(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 0)
        elif self.phase is Phase.ENTERING_OFFBOARD and self._streamed >= STREAM_BEFORE_OFFBOARD:
            if not self._asked_offboard:
                self._asked_offboard = True
                self._queue(
                    M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, *p.set_mode_params(Mode.OFFBOARD)
                )
            elif not self._commands:
                self._enter(Phase.FLYING)
                # the landed state was for the take-off: back to the autopilot's default rate
                self._queue(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 0)

    def _took_off(self) -> bool:
        s = self.state
        return s.landed_state == M.MAV_LANDED_STATE_IN_AIR and -s.position[2] >= self.altitude_m - ALTITUDE_TOLERANCE_M

    def _enter(self, phase: Phase) -> None:
        self.phase = phase
        if phase is Phase.FLYING:  # ArduPilot is in GUIDED already; PX4's next heartbeat says OFFBOARD
            self._in_offboard = self.state.mode is Mode.OFFBOARD

    def _fail(self, reason: str) -> None:
        self.phase, self.failure = Phase.FAILED, reason

    def _queue(self, command: int, *params: float, max_attempts: int = MAX_ATTEMPTS) -> None:
        self._commands.append(self._command(command, *params, max_attempts=max_attempts))

    @staticmethod
    def _command(command: int, *params: float, max_attempts: int = MAX_ATTEMPTS) -> _Command:
        return _Command(command, tuple(params) + (0.0,) * (7 - len(params)), max_attempts=max_attempts)

    def _setpoints(self, velocity_ne: np.ndarray | None) -> list[mavlink.MAVLink_message]:
        if self.phase is Phase.ENTERING_OFFBOARD:
            self._streamed += 1
            return [self._velocity_setpoint(np.zeros(2))]
        if self.phase is Phase.FLYING:
            return [self._velocity_setpoint(np.zeros(2) if velocity_ne is None else velocity_ne)]
        return []

    def _velocity_setpoint(self, velocity_ne: np.ndarray) -> mavlink.MAVLink_message:
        self.command_ne = np.asarray(velocity_ne, dtype=float)
        vz = float(climb_velocity(self.state.position[2], self.altitude_m))
        self.altitude_limited = self.max_altitude_m is not None and -self.state.position[2] > self.max_altitude_m
        if self.altitude_limited:
            vz = MAX_CLIMB  # down: above the ceiling nothing climbs
        return self.mav.set_position_target_local_ned_encode(
            max(self.state.time_ns, 0) // 1_000_000,
            self.target_system,
            M.MAV_COMP_ID_AUTOPILOT1,
            M.MAV_FRAME_LOCAL_NED,
            VELOCITY_ONLY,
            0,
            0,
            0,
            float(self.command_ne[0]),
            float(self.command_ne[1]),
            vz,
            0,
            0,
            0,
            0,
            0,
        )

    def _command_out(self, now_ns: int) -> list[mavlink.MAVLink_message]:
        if not self._commands:
            return []
        head = self._commands[0]
        if head.refused_ns is not None:
            if now_ns - head.refused_ns < RETRY_AFTER_S * NS:
                return []
            head.refused_ns, head.sent_ns = None, None
        if head.sent_ns is not None and now_ns - head.sent_ns < ACK_TIMEOUT_S * NS:
            return []
        if head.attempts >= head.max_attempts:
            self._fail(f"command {head.command} not accepted after {head.attempts} attempts")
            self._commands.clear()
            return []
        head.attempts += 1
        head.sent_ns = now_ns
        return [
            self.mav.command_long_encode(
                self.target_system, M.MAV_COMP_ID_AUTOPILOT1, head.command, min(head.attempts - 1, 255), *head.params
            )
        ]


def _autopilot_heartbeat(msg: mavlink.MAVLink_message) -> bool:
    """A HEARTBEAT of an autopilot (not of a ground station, a camera or another companion)."""
    return (
        msg.get_type() == "HEARTBEAT"
        and msg.get_srcComponent() == M.MAV_COMP_ID_AUTOPILOT1
        and msg.autopilot != M.MAV_AUTOPILOT_INVALID
    )
