"""The failsafes that watch the vehicle's surroundings: the geofence and the ground station's link.
Each update checks both (``Failsafes.check``); what fires is said in the persona's words and
answered with the persona's action (``Persona.fence_response``, ``Persona.gcs_loss_response``),
which the autopilot carries out (``Autopilot.failsafe``).
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from contracts.units import NS
from vehicles.fence import Breach, FenceType, Geofence, Zone
from vehicles.personas import Failsafe, Mode, Persona
from vehicles.settings import AutopilotSettings


class LinkTexts(NamedTuple):
    lost: str
    regained: str


GCS_TEXTS = {
    "px4": LinkTexts("Connection to ground station lost", "Connection to ground station regained"),
    "ardupilot": LinkTexts("GCS Failsafe", "GCS Failsafe Cleared"),
}
"""The link-loss failsafe's texts per persona."""


class Guarded(Protocol):
    """What the failsafes reach of the autopilot (``vehicles.autopilot.Autopilot``)."""

    persona: Persona
    settings: AutopilotSettings
    now_ns: int
    mode: Mode

    @property
    def position(self) -> np.ndarray: ...

    @property
    def on_ground(self) -> bool: ...

    def say(self, severity: int, text: str) -> None: ...

    def failsafe(self, response: Failsafe) -> None: ...

    def disarm_now(self, text: str) -> None: ...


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
        self._fence: tuple[AutopilotSettings, tuple[Zone, ...], Geofence] | None = None
        self.gcs_heard_ns: int | None = None
        """When the ground station's heartbeat was last heard; None: never (no failsafe then)."""
        self.gcs_lost = False

    def check(self) -> None:
        """Once an update, while armed."""
        self._check_fence()
        self._check_gcs()

    @property
    def geofence(self) -> Geofence:
        """The fence in force: the uploaded zones and the persona's fence parameters."""
        s = self.ap.settings
        cached = self._fence
        if cached is None or cached[0] is not s or cached[1] is not self.zones:
            ardupilot = self.ap.persona.name == "ardupilot"
            fence = Geofence(
                self.zones,
                s.fence_radius_m,
                s.fence_alt_max_m,
                FenceType(s.fence_types) if ardupilot else FenceType(7),
                union=not ardupilot,
            )
            cached = self._fence = (s, self.zones, fence)
        return cached[2]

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
        if self.gcs_lost or heard is None or s.gcs_loss_action == 0 or ap.now_ns - heard <= s.gcs_timeout_s * NS:
            return
        response = ap.persona.gcs_loss_response(s.gcs_loss_action, ap.mode is Mode.MISSION)
        if response is None:
            return
        self.gcs_lost = True
        ap.say(mavlink.MAV_SEVERITY_CRITICAL, GCS_TEXTS[ap.persona.name].lost)
        if not ap.on_ground:
            ap.failsafe(response)
        elif ap.persona.name == "ardupilot":  # landed: ArduCopter disarms, PX4 does nothing
            ap.disarm_now("Disarmed: ground station lost")


__all__ = ["GCS_TEXTS", "Failsafes", "Guarded", "LinkTexts"]
