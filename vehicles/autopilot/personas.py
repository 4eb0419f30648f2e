"""How a vehicle presents itself: PX4 or ArduPilot mode numbers, frames and rules.

The flight logic (``vehicles.autopilot.flight``) works with a small set of internal modes; a persona
maps them to the ``custom_mode`` numbers and the rules that clients of that autopilot rely on.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from vehicles.autopilot.settings import AutopilotSettings


class Mode(enum.Enum):
    """Internal flight modes. OFFBOARD is PX4 OFFBOARD and ArduPilot GUIDED."""

    HOLD = "hold"
    TAKEOFF = "takeoff"
    LAND = "land"
    RTL = "rtl"
    OFFBOARD = "offboard"
    MISSION = "mission"
    """PX4 AUTO.MISSION, ArduPilot AUTO."""
    NO_PILOT_POSCTL = "no_pilot_posctl"
    """PX4's POSCTL entered by an offboard loss (COM_OBL_RC_ACT 0) with no pilot's sticks: PX4's
    flight-task failsafe flies it, a descent at MPC_LAND_SPEED to the ground (what PX4 v1.16.2
    SITL does, tests/conformance "setpoints"). Never asked for: POSCTL is a manual mode."""


class Failsafe(enum.Enum):
    """What a failsafe makes the vehicle do: a geofence breach (``Persona.fence_response``), the
    ground station's link lost (``Persona.gcs_loss_response``)."""

    REPORT = "report"
    HOLD = "hold"
    RTL = "rtl"
    LAND = "land"
    TERMINATE = "terminate"
    POSCTL = "position mode"
    """PX4's fallback to position mode (``Mode.NO_PILOT_POSCTL`` without a pilot)."""


class BatteryLevel(enum.IntEnum):
    """A battery's warning level, as BATTERY_STATUS's MAV_BATTERY_CHARGE_STATE counts them."""

    OK = 1
    LOW = 2
    CRITICAL = 3
    EMERGENCY = 4


@dataclass(frozen=True)
class Firmware:
    """What AUTOPILOT_VERSION says of the firmware."""

    version: tuple[int, int, int]
    """(major, minor, patch) of a release."""
    capabilities: int
    """MAV_PROTOCOL_CAPABILITY bits of what the emulator really supports in this persona."""
    version_type: int = mavlink.FIRMWARE_VERSION_TYPE_OFFICIAL
    """FIRMWARE_VERSION_TYPE: a release, or a development build (ArduPilot's master)."""

    @property
    def sw_version(self) -> int:
        """flight_sw_version: major << 24 | minor << 16 | patch << 8 | FIRMWARE_VERSION_TYPE."""
        major, minor, patch = self.version
        return (major << 24) | (minor << 16) | (patch << 8) | self.version_type


C = mavlink
SHARED_CAPABILITIES = (
    C.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | C.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | C.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | C.MAV_PROTOCOL_CAPABILITY_FTP
    | C.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | C.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION
    | C.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | C.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | C.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
)
"""Both personas: missions (float and int items, fence and rally), COMMAND_INT, MAVFTP, local
setpoints, flight termination, MAVLink 2. Not attitude or global setpoints, nor terrain."""


class Persona:
    """Base of the two personas; see the subclasses for the numbers."""

    name: str
    autopilot: int
    firmware: Firmware
    setpoint_frames: frozenset[int]
    takeoff_needs_guided: bool
    """ArduPilot takes off only in GUIDED; PX4 switches to AUTO.TAKEOFF itself."""
    setpoints_need_offboard_mode: bool
    """ArduPilot ignores setpoints outside GUIDED; PX4 buffers them (that is its stream check)."""
    home_is_mission_item_0: bool
    """ArduPilot keeps home as mission item 0 (the flight starts at item 1); PX4 does not."""
    arm_refused: int
    """The COMMAND_ACK result of an arming the checks refuse: PX4 TEMPORARILY_REJECTED, ArduCopter
    FAILED (tests/conformance, "arming")."""
    unknown_message: int
    """The result of MAV_CMD_REQUEST_MESSAGE for a message the firmware does not have: PX4
    DENIED, ArduCopter FAILED (tests/conformance, "bad_commands")."""
    gcs_heartbeat_timeout_s: float
    """How long after its last heartbeat the ground station still counts as there, before the
    link-loss timeout starts: PX4 2.5 s (its telemetry status's HEARTBEAT_TIMEOUT_US, then
    COM_DL_LOSS_T), ArduCopter 0 (FS_GCS_TIMEOUT from the last heartbeat)."""

    def default_settings(self) -> AutopilotSettings:
        """The firmware's own defaults of the parameters the persona serves."""
        raise NotImplementedError

    def fence_response(self, action: int) -> Failsafe:
        """What the firmware does on a breach, given its fence action parameter."""
        raise NotImplementedError

    def gcs_loss_response(self, action: int, in_mission: bool) -> Failsafe | None:
        """What the firmware does when its ground station goes silent; None: nothing (off)."""
        raise NotImplementedError

    def is_gcs(self, msg: mavlink.MAVLink_message, settings: AutopilotSettings) -> bool:
        """Whether a HEARTBEAT is the ground station's, the one the link-loss failsafe watches."""
        raise NotImplementedError

    def offboard_loss_response(self, settings: AutopilotSettings) -> Failsafe | None:
        """What follows the hold when the offboard/guided setpoints stop; None: the hold stays."""
        raise NotImplementedError

    def battery_level(self, pct: float, settings: AutopilotSettings) -> BatteryLevel:
        """The warning level of a battery at ``pct`` % of its charge."""
        raise NotImplementedError

    def battery_response(self, level: BatteryLevel, settings: AutopilotSettings) -> Failsafe:
        """What the firmware does when the battery reaches ``level`` (REPORT: a warning only)."""
        raise NotImplementedError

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
    4 MISSION, 5 RTL, 6 LAND), main 6 OFFBOARD."""

    name = "px4"
    autopilot = mavlink.MAV_AUTOPILOT_PX4
    firmware = Firmware(
        (1, 16, 2),
        SHARED_CAPABILITIES | C.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE | C.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT,
    )
    """PX4 v1.16.2, the release its conformance transcript was recorded from; PX4 claims both
    parameter encodings, and sends the bytewise one."""
    setpoint_frames = frozenset({mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_NED})
    takeoff_needs_guided = False
    setpoints_need_offboard_mode = False
    home_is_mission_item_0 = False
    arm_refused = C.MAV_RESULT_TEMPORARILY_REJECTED
    unknown_message = C.MAV_RESULT_DENIED
    gcs_heartbeat_timeout_s = 2.5
    _MODES = {
        Mode.HOLD: _Px4Mode(4, 3),
        Mode.TAKEOFF: _Px4Mode(4, 2),
        Mode.MISSION: _Px4Mode(4, 4),
        Mode.RTL: _Px4Mode(4, 5),
        Mode.LAND: _Px4Mode(4, 6),
        Mode.OFFBOARD: _Px4Mode(6, 0),
        Mode.NO_PILOT_POSCTL: _Px4Mode(3, 0),
    }
    _NAMES = {
        Mode.HOLD: "AUTO.LOITER",
        Mode.TAKEOFF: "AUTO.TAKEOFF",
        Mode.MISSION: "AUTO.MISSION",
        Mode.RTL: "AUTO.RTL",
        Mode.LAND: "AUTO.LAND",
        Mode.OFFBOARD: "OFFBOARD",
        Mode.NO_PILOT_POSCTL: "POSCTL",
    }
    _FENCE = {1: Failsafe.REPORT, 2: Failsafe.HOLD, 3: Failsafe.RTL, 4: Failsafe.TERMINATE}
    """GF_ACTION: 0 none, 1 warning, 2 hold, 3 return, 4 terminate, 5 land."""

    def default_settings(self) -> AutopilotSettings:
        return AutopilotSettings()  # PX4's are the settings' own defaults

    def fence_response(self, action: int) -> Failsafe:
        return Failsafe.LAND if action == 5 else self._FENCE.get(action, Failsafe.REPORT)

    _LINK_LOSS = {1: Failsafe.HOLD, 2: Failsafe.RTL, 3: Failsafe.LAND, 5: Failsafe.TERMINATE, 6: Failsafe.TERMINATE}
    """NAV_DLL_ACT: 0 disabled, 1 hold, 2 return, 3 land, 5 terminate, 6 lockdown (motors off)."""

    def gcs_loss_response(self, action: int, in_mission: bool) -> Failsafe | None:
        return self._LINK_LOSS.get(action)

    def is_gcs(self, msg: mavlink.MAVLink_message, settings: AutopilotSettings) -> bool:
        return msg.type == mavlink.MAV_TYPE_GCS  # PX4's data link: any ground station

    _OFFBOARD_LOSS = {3: Failsafe.RTL, 4: Failsafe.LAND, 5: Failsafe.HOLD, 6: Failsafe.TERMINATE, 7: Failsafe.TERMINATE}
    """COM_OBL_RC_ACT: 0 position mode (the default), 1 altitude, 2 stabilized, 3 return, 4 land,
    5 hold, 6 terminate, 7 disarm. 1 and 2, manual modes without a pilot, are flown as 0 is."""

    def offboard_loss_response(self, settings: AutopilotSettings) -> Failsafe | None:
        return self._OFFBOARD_LOSS.get(settings.offboard_loss_action, Failsafe.POSCTL)

    def battery_level(self, pct: float, settings: AutopilotSettings) -> BatteryLevel:
        if pct <= settings.battery_emergency_pct:
            return BatteryLevel.EMERGENCY
        if pct <= settings.battery_critical_pct:
            return BatteryLevel.CRITICAL
        return BatteryLevel.LOW if pct <= settings.battery_min_pct else BatteryLevel.OK

    def battery_response(self, level: BatteryLevel, settings: AutopilotSettings) -> Failsafe:
        """COM_LOW_BAT_ACT acts from the critical level on: 1 return, 2 land, 3 return, then land
        at the emergency level; 0 and the low level only warn (PX4's failsafe table)."""
        action = settings.battery_low_action
        if level < BatteryLevel.CRITICAL or action == 0:
            return Failsafe.REPORT
        if action == 2 or (action == 3 and level is BatteryLevel.EMERGENCY):
            return Failsafe.LAND
        return Failsafe.RTL

    def custom_mode(self, mode: Mode) -> int:
        m = self._MODES[mode]
        return (m.main << 16) | (m.sub << 24)

    def mode_from_custom(self, main: int, sub: int) -> Mode | None:
        for mode, m in self._MODES.items():
            if m.main == main and (m.sub == sub or main == 6) and mode is not Mode.NO_PILOT_POSCTL:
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
    """ArduPilot Copter: plain mode numbers (AUTO 3, GUIDED 4, LOITER 5, RTL 6, LAND 9, BRAKE 17)."""

    name = "ardupilot"
    autopilot = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    firmware = Firmware(
        (4, 7, 0), SHARED_CAPABILITIES | C.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT, C.FIRMWARE_VERSION_TYPE_DEV
    )
    """ArduCopter 4.7-dev (master at 6a8c9b91f2), the build its conformance transcript was
    recorded from: its names (MAV_SYSID, MAV_GCS_SYSID) and defaults."""
    setpoint_frames = frozenset(
        {
            mavlink.MAV_FRAME_LOCAL_NED,
            mavlink.MAV_FRAME_LOCAL_OFFSET_NED,
            mavlink.MAV_FRAME_BODY_NED,
            mavlink.MAV_FRAME_BODY_OFFSET_NED,
        }
    )
    takeoff_needs_guided = True
    setpoints_need_offboard_mode = True
    home_is_mission_item_0 = True
    arm_refused = C.MAV_RESULT_FAILED
    unknown_message = C.MAV_RESULT_FAILED
    gcs_heartbeat_timeout_s = 0.0
    AUTO, GUIDED, LOITER, RTL, LAND, BRAKE = 3, 4, 5, 6, 9, 17
    _NUMBERS = {
        Mode.HOLD: LOITER,
        Mode.TAKEOFF: GUIDED,
        Mode.MISSION: AUTO,
        Mode.RTL: RTL,
        Mode.LAND: LAND,
        Mode.OFFBOARD: GUIDED,
    }
    _NAMES = {AUTO: "AUTO", GUIDED: "GUIDED", LOITER: "LOITER", RTL: "RTL", LAND: "LAND", BRAKE: "BRAKE"}
    _FENCE = {
        1: Failsafe.RTL,
        2: Failsafe.LAND,
        3: Failsafe.RTL,
        4: Failsafe.HOLD,
        5: Failsafe.RTL,
        6: Failsafe.HOLD,
    }
    """FENCE_ACTION: 0 report, 1 RTL or land, 2 land, 3 SmartRTL or RTL, 4 brake or land,
    5 SmartRTL or land, 6 guided; SmartRTL is taken as RTL and brake and guided as a hold."""

    def default_settings(self) -> AutopilotSettings:
        """ArduCopter's defaults, as its SITL reports them (docs/personas.md)."""
        return AutopilotSettings(
            takeoff_alt_m=2.5,
            takeoff_speed=2.5,
            land_speed=0.5,
            land_alt2_m=10.0,
            disarm_after_land_s=0.0,
            position_gain=1.0,
            rtl_alt_m=15.0,
            cruise_speed=10.0,
            cruise_accel=2.5,
            auto_climb=2.5,
            auto_descent=1.5,
            acceptance_radius_m=2.0,
            fence_enabled=False,
            fence_action=1,
            fence_radius_m=150.0,
            fence_alt_max_m=100.0,
            battery_capacity_mah=3300.0,
            battery_min_pct=0.0,
            battery_low_action=0,
            gcs_timeout_s=5.0,
        )

    def fence_response(self, action: int) -> Failsafe:
        return self._FENCE.get(action, Failsafe.REPORT)

    _GCS_LOSS = {
        1: Failsafe.RTL,
        3: Failsafe.RTL,
        4: Failsafe.LAND,
        5: Failsafe.LAND,
        6: Failsafe.RTL,
        7: Failsafe.LAND,
    }
    """FS_GCS_ENABLE: 0 off, 1 RTL, 2 RTL or go on with the mission, 3 SmartRTL or RTL, 4 SmartRTL
    or land, 5 land, 6 the mission's landing or RTL, 7 brake or land; SmartRTL is taken as RTL
    (3), as landing (4), and the mission's landing as RTL."""

    def gcs_loss_response(self, action: int, in_mission: bool) -> Failsafe | None:
        if action == 2:
            return Failsafe.REPORT if in_mission else Failsafe.RTL
        return self._GCS_LOSS.get(action)

    def is_gcs(self, msg: mavlink.MAVLink_message, settings: AutopilotSettings) -> bool:
        return msg.get_srcSystem() == settings.gcs_system_id  # MAV_GCS_SYSID's heartbeats only

    def offboard_loss_response(self, settings: AutopilotSettings) -> Failsafe | None:
        return None  # GUIDED stops after GUID_TIMEOUT and holds; only FS_GCS_ENABLE lands it

    def battery_level(self, pct: float, settings: AutopilotSettings) -> BatteryLevel:
        remaining = settings.battery_capacity_mah * pct / 100.0
        if 0 < settings.battery_critical_mah and remaining <= settings.battery_critical_mah:
            return BatteryLevel.CRITICAL
        if 0 < settings.battery_low_mah and remaining <= settings.battery_low_mah:
            return BatteryLevel.LOW
        return BatteryLevel.OK

    _BATTERY = {1: Failsafe.LAND, 2: Failsafe.RTL, 3: Failsafe.RTL, 4: Failsafe.LAND, 5: Failsafe.TERMINATE}
    """BATT_FS_LOW_ACT / BATT_FS_CRT_ACT: 0 warn, 1 land, 2 RTL, 3 SmartRTL or RTL, 4 SmartRTL or
    land, 5 terminate (SmartRTL taken as its fallback)."""

    def battery_response(self, level: BatteryLevel, settings: AutopilotSettings) -> Failsafe:
        if level is BatteryLevel.OK:
            return Failsafe.REPORT
        action = settings.battery_critical_action if level >= BatteryLevel.CRITICAL else settings.battery_low_action
        return self._BATTERY.get(action, Failsafe.REPORT)

    def custom_mode(self, mode: Mode) -> int:
        return self._NUMBERS[mode]

    def mode_from_custom(self, main: int, sub: int) -> Mode | None:
        return {
            self.AUTO: Mode.MISSION,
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
