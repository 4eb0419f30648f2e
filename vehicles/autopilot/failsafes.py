"""The failsafes that watch the vehicle and its surroundings: the geofence, the ground station's
link, the offboard setpoints' follow-up, the position estimate and the battery. Each update
checks them all (``Failsafes.check``); what fires is said in the persona's words and answered with
the persona's action (``Persona.fence_response``, ``gcs_loss_response``, ``offboard_loss_response``,
``battery_response``), which the autopilot carries out (``Autopilot.failsafe``).

PX4 holds for COM_FAIL_ACT_T before the action of a link loss, an offboard loss or a battery
failsafe (``Failsafes.later``): a command that changes the mode meanwhile cancels it, as a pilot's
would. An offboard loss with COM_OBL_RC_ACT 0 (position mode) is not delayed: PX4 falls back to
POSCTL at once, and without a pilot's sticks descends (``Mode.NO_PILOT_POSCTL``).
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from contracts.units import NS
from vehicles.autopilot.fence import Breach, FenceType, Geofence, Zone
from vehicles.autopilot.personas import BatteryLevel, Failsafe, Mode, Persona
from vehicles.autopilot.settings import AutopilotSettings


class LinkTexts(NamedTuple):
    lost: str
    regained: str


GCS_TEXTS = {
    "px4": LinkTexts("Connection to ground station lost", "Connection to ground station regained"),
    "ardupilot": LinkTexts("GCS Failsafe", "GCS Failsafe Cleared"),
}
"""The link-loss failsafe's texts per persona."""
POSITION_LOSS_S = 1.0
"""How long the position estimate may be bad before its failsafe (PX4 COM_POS_FS_DELAY; ArduPilot:
10 EKF checks at 10 Hz)."""
NEEDS_POSITION = (Mode.HOLD, Mode.OFFBOARD, Mode.MISSION, Mode.RTL, Mode.TAKEOFF)
BATTERY_TEXTS = {
    "px4": {
        BatteryLevel.LOW: "Low battery level! Return advised",
        BatteryLevel.CRITICAL: "Critical battery level! Land now",
        BatteryLevel.EMERGENCY: "Emergency battery level! Landing",
    },
    "ardupilot": {
        BatteryLevel.LOW: "Battery 1 is low",
        BatteryLevel.CRITICAL: "Battery 1 is critical",
        BatteryLevel.EMERGENCY: "Battery 1 is critical",
    },
}


class Guarded(Protocol):
    """What the failsafes reach of the autopilot (``vehicles.autopilot.flight.Autopilot``)."""

    persona: Persona
    settings: AutopilotSettings
    now_ns: int
    mode: Mode
    gps_lost: bool
    home_ne: tuple[float, float]

    @property
    def position(self) -> np.ndarray: ...

    @property
    def battery_pct(self) -> float: ...

    @property
    def on_ground(self) -> bool: ...

    def say(self, severity: int, text: str) -> None: ...

    def failsafe(self, response: Failsafe) -> None: ...

    def disarm_now(self, text: str) -> None: ...

    def land_without_position(self) -> None: ...


class Failsafes:
    """The geofence in force and the ground station's link, for one armed vehicle."""

    def __init__(self, ap: Guarded) -> None:
        self.ap = ap
        self.zones: tuple[Zone, ...] = ()
        """The uploaded fence list's zones."""
        self.breach: Breach | None = None
        self.breach_count = 0
        self.breach_ms = 0
        """Time since boot (ms) of the last breach (FENCE_STATUS)."""
        self._fence: tuple[AutopilotSettings, tuple[Zone, ...], tuple[float, float], Geofence] | None = None
        self.gcs_heard_ns: int | None = None
        """When the ground station's heartbeat was last heard; None: never (no failsafe then)."""
        self.gcs_lost = False
        self.pending: tuple[Failsafe, int, Mode] | None = None
        """A delayed action: what, when (ns), and the mode it waits in (a change cancels it)."""
        self.position_bad_ns: int | None = None
        """Since when the position estimate is bad; None while it is good."""
        self.position_failsafe = False
        self.battery_level = BatteryLevel.OK

    def check(self) -> None:
        """Once an update, while armed."""
        self._check_fence()
        self._check_gcs()
        self._check_position()
        self._check_battery()
        self._check_pending()

    def later(self, response: Failsafe) -> None:
        """``response`` after PX4's COM_FAIL_ACT_T in a hold (at once without a delay, and for
        ArduPilot, which has none). Nothing on the ground."""
        ap = self.ap
        if ap.on_ground:
            return
        delay = ap.settings.failsafe_delay_s if ap.persona.name == "px4" else 0.0
        if response is Failsafe.HOLD or delay <= 0:
            ap.failsafe(response)
            return
        if ap.mode is not Mode.HOLD:
            ap.failsafe(Failsafe.HOLD)
        self.pending = (response, ap.now_ns + int(delay * NS), ap.mode)

    def _check_pending(self) -> None:
        if self.pending is None:
            return
        response, due_ns, mode = self.pending
        if self.ap.mode is not mode:
            self.pending = None  # someone changed the mode: the failsafe is theirs now
        elif self.ap.now_ns >= due_ns:
            self.pending = None
            self.ap.say(mavlink.MAV_SEVERITY_CRITICAL, f"Failsafe activated: switching to {response.value}")
            self.ap.failsafe(response)

    @property
    def geofence(self) -> Geofence:
        """The fence in force: the uploaded zones and the persona's fence parameters."""
        s = self.ap.settings
        cached, home = self._fence, self.ap.home_ne
        if cached is None or cached[0] is not s or cached[1] is not self.zones or cached[2] != home:
            ardupilot = self.ap.persona.name == "ardupilot"
            fence = Geofence(
                self.zones,
                s.fence_radius_m,
                s.fence_alt_max_m,
                FenceType(s.fence_types) if ardupilot else FenceType(7),
                union=not ardupilot,
                home_ne=home,
            )
            cached = self._fence = (s, self.zones, home, fence)
        return cached[3]

    @property
    def enforced(self) -> bool:
        return self.ap.settings.fence_enabled and self.geofence.defined

    def _check_fence(self) -> None:
        ap = self.ap
        breach = self.geofence.breach(*map(float, ap.position)) if self.enforced else None
        if breach is None or self.breach is not None:
            self.breach = breach
            return
        self.breach = breach
        self.breach_count += 1
        self.breach_ms = ap.now_ns // 1_000_000
        response = ap.persona.fence_response(ap.settings.fence_action)
        ap.say(mavlink.MAV_SEVERITY_CRITICAL, f"Fence breached: {breach.name.lower()}, {response.value}")
        if not ap.on_ground:
            ap.failsafe(response)

    def heard_gcs(self) -> None:
        """The ground station's heartbeat (``Persona.is_gcs``) arrived now."""
        self.gcs_heard_ns = self.ap.now_ns
        if self.gcs_lost:
            self.gcs_lost = False
            self.ap.say(mavlink.MAV_SEVERITY_INFO, GCS_TEXTS[self.ap.persona.name].regained)

    def _check_gcs(self) -> None:
        """The link-loss failsafe: a ground station heard once and silent for the timeout."""
        ap, s = self.ap, self.ap.settings
        heard = self.gcs_heard_ns
        timeout_s = ap.persona.gcs_heartbeat_timeout_s + s.gcs_timeout_s
        if self.gcs_lost or heard is None or s.gcs_loss_action == 0 or ap.now_ns - heard <= timeout_s * NS:
            return
        response = ap.persona.gcs_loss_response(s.gcs_loss_action, ap.mode is Mode.MISSION)
        if response is None:
            return
        self.gcs_lost = True
        ap.say(mavlink.MAV_SEVERITY_CRITICAL, GCS_TEXTS[ap.persona.name].lost)
        if not ap.on_ground:
            self.later(response)
        elif ap.persona.name == "ardupilot":  # landed: ArduCopter disarms, PX4 does nothing
            ap.disarm_now("Disarmed: ground station lost")

    def _check_position(self) -> None:
        """A bad position estimate for POSITION_LOSS_S: a landing without position, in the modes
        that need one (PX4's descend, ArduPilot's EKF failsafe)."""
        ap = self.ap
        if not ap.gps_lost:
            if self.position_failsafe and ap.persona.name == "ardupilot":
                ap.say(mavlink.MAV_SEVERITY_CRITICAL, "EKF Failsafe Cleared")
            self.position_bad_ns, self.position_failsafe = None, False
            return
        if self.position_bad_ns is None:
            self.position_bad_ns = ap.now_ns
        if self.position_failsafe or ap.now_ns - self.position_bad_ns < POSITION_LOSS_S * NS:
            return
        self.position_failsafe = True
        self.pending = None
        if ap.persona.name == "ardupilot":
            ap.say(mavlink.MAV_SEVERITY_CRITICAL, "EKF variance")
        if ap.on_ground or ap.mode not in NEEDS_POSITION:
            ap.say(
                mavlink.MAV_SEVERITY_CRITICAL,
                "EKF Failsafe" if ap.persona.name == "ardupilot" else "No position estimate",
            )
            return
        ap.land_without_position()
        ap.say(
            mavlink.MAV_SEVERITY_CRITICAL,
            "EKF Failsafe: changed to LAND Mode"
            if ap.persona.name == "ardupilot"
            else "Failsafe: no position estimate, descending",
        )

    def _check_battery(self) -> None:
        """Each new warning level is said once, and answered with the persona's action."""
        ap = self.ap
        level = ap.persona.battery_level(ap.battery_pct, ap.settings)
        if level <= self.battery_level:
            return
        self.battery_level = level
        ap.say(mavlink.MAV_SEVERITY_CRITICAL, BATTERY_TEXTS[ap.persona.name][level])
        response = ap.persona.battery_response(level, ap.settings)
        if response is not Failsafe.REPORT and not self.position_failsafe:
            self.later(response)


__all__ = ["GCS_TEXTS", "Failsafes", "Guarded", "LinkTexts"]
