"""How a vehicle presents itself: PX4 or ArduPilot mode numbers, frames and rules.

The flight logic (``vehicles.autopilot``) works with a small set of internal modes; a persona
maps them to the ``custom_mode`` numbers and the rules that clients of that autopilot rely on.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink


class Mode(enum.Enum):
    """Internal flight modes. OFFBOARD is PX4 OFFBOARD and ArduPilot GUIDED."""

    HOLD = "hold"
    TAKEOFF = "takeoff"
    LAND = "land"
    RTL = "rtl"
    OFFBOARD = "offboard"


class Persona:
    """Base of the two personas; see the subclasses for the numbers."""

    name: str
    autopilot: int
    setpoint_frames: frozenset[int]
    disarm_after_land_s: float
    takeoff_needs_guided: bool
    """ArduPilot takes off only in GUIDED; PX4 switches to AUTO.TAKEOFF itself."""
    setpoints_need_offboard_mode: bool
    """ArduPilot ignores setpoints outside GUIDED; PX4 buffers them (that is its stream check)."""

    def custom_mode(self, mode: Mode) -> int:
        raise NotImplementedError

    def mode_from_custom(self, main: int, sub: int) -> Mode | None:
        """Internal mode of a DO_SET_MODE (param2 = main, param3 = sub) or SET_MODE, or None."""
        raise NotImplementedError

    def mode_from_custom_mode(self, custom_mode: int) -> Mode | None:
        """Internal mode of a HEARTBEAT/SET_MODE ``custom_mode``, or None."""
        raise NotImplementedError

    def mode_name(self, mode: Mode) -> str:
        raise NotImplementedError

    def set_mode_params(self, mode: Mode) -> tuple[int, int]:
        """(param2, param3) of the DO_SET_MODE a ground station sends for ``mode``."""
        raise NotImplementedError


@dataclass(frozen=True)
class _Px4Mode:
    main: int
    sub: int = 0


class Px4Persona(Persona):
    """PX4: ``custom_mode = main << 16 | sub << 24``; main 4 AUTO (sub 2 TAKEOFF, 3 LOITER,
    5 RTL, 6 LAND), main 6 OFFBOARD."""

    name = "px4"
    autopilot = mavlink.MAV_AUTOPILOT_PX4
    setpoint_frames = frozenset({mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_NED})
    disarm_after_land_s = 2.0
    """COM_DISARM_LAND."""
    takeoff_needs_guided = False
    setpoints_need_offboard_mode = False
    _MODES = {
        Mode.HOLD: _Px4Mode(4, 3),
        Mode.TAKEOFF: _Px4Mode(4, 2),
        Mode.RTL: _Px4Mode(4, 5),
        Mode.LAND: _Px4Mode(4, 6),
        Mode.OFFBOARD: _Px4Mode(6, 0),
    }
    _NAMES = {
        Mode.HOLD: "AUTO.LOITER",
        Mode.TAKEOFF: "AUTO.TAKEOFF",
        Mode.RTL: "AUTO.RTL",
        Mode.LAND: "AUTO.LAND",
        Mode.OFFBOARD: "OFFBOARD",
    }

    def custom_mode(self, mode: Mode) -> int:
        m = self._MODES[mode]
        return (m.main << 16) | (m.sub << 24)

    def mode_from_custom(self, main: int, sub: int) -> Mode | None:
        for mode, m in self._MODES.items():
            if m.main == main and (m.sub == sub or main == 6):
                return mode
        return None

    def mode_from_custom_mode(self, custom_mode: int) -> Mode | None:
        return self.mode_from_custom((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)

    def mode_name(self, mode: Mode) -> str:
        return self._NAMES[mode]

    def set_mode_params(self, mode: Mode) -> tuple[int, int]:
        m = self._MODES[mode]
        return m.main, m.sub


class ArduPilotPersona(Persona):
    """ArduPilot Copter: plain mode numbers (GUIDED 4, LOITER 5, RTL 6, LAND 9, BRAKE 17)."""

    name = "ardupilot"
    autopilot = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    setpoint_frames = frozenset(
        {
            mavlink.MAV_FRAME_LOCAL_NED,
            mavlink.MAV_FRAME_LOCAL_OFFSET_NED,
            mavlink.MAV_FRAME_BODY_NED,
            mavlink.MAV_FRAME_BODY_OFFSET_NED,
        }
    )
    disarm_after_land_s = 0.0
    takeoff_needs_guided = True
    setpoints_need_offboard_mode = True
    GUIDED, LOITER, RTL, LAND, BRAKE = 4, 5, 6, 9, 17
    _NUMBERS = {Mode.HOLD: LOITER, Mode.TAKEOFF: GUIDED, Mode.RTL: RTL, Mode.LAND: LAND, Mode.OFFBOARD: GUIDED}
    _NAMES = {GUIDED: "GUIDED", LOITER: "LOITER", RTL: "RTL", LAND: "LAND", BRAKE: "BRAKE"}

    def custom_mode(self, mode: Mode) -> int:
        return self._NUMBERS[mode]

    def mode_from_custom(self, main: int, sub: int) -> Mode | None:
        return {
            self.GUIDED: Mode.OFFBOARD,
            self.LOITER: Mode.HOLD,
            self.BRAKE: Mode.HOLD,
            self.RTL: Mode.RTL,
            self.LAND: Mode.LAND,
        }.get(main)

    def mode_from_custom_mode(self, custom_mode: int) -> Mode | None:
        return self.mode_from_custom(custom_mode, 0)

    def mode_name(self, mode: Mode) -> str:
        return self._NAMES[self._NUMBERS[mode]]

    def set_mode_params(self, mode: Mode) -> tuple[int, int]:
        return self._NUMBERS[mode], 0


PERSONAS: dict[str, type[Persona]] = {"px4": Px4Persona, "ardupilot": ArduPilotPersona}


def persona_of_autopilot(autopilot: int) -> Persona | None:
    """The persona whose HEARTBEAT.autopilot is ``autopilot`` (how a client tells them apart)."""
    for cls in PERSONAS.values():
        if cls.autopilot == autopilot:
            return cls()
    return None


def persona(name: str) -> Persona:
    try:
        return PERSONAS[name]()
    except KeyError:
        raise ValueError(f"unknown persona {name!r}; choose from {sorted(PERSONAS)}") from None
