"""How each persona's observations are held to its firmware's transcript: for every field of every
dialogue, one of three named rules. ``Exact``: the same value. ``Within``: numbers within a
tolerance. ``Differs``: it may differ, and why (the persona does not emulate it, or the airframe
of the identified model is the reference rather than the firmware's default).

A field is found by its name (``dialogue.field``); a rule's key may be a pattern (``fnmatch``),
the first that matches wins, so that the list reads from the particular to the general. A field
no rule names fails the comparison: every field is decided on purpose.
"""

from __future__ import annotations

import fnmatch
import math
from dataclasses import dataclass
from typing import Any

from tests.conformance.dialogues import ARDUPILOT, PX4


@dataclass(frozen=True)
class Exact:
    """The persona answers as the firmware does."""


@dataclass(frozen=True)
class Within:
    """A measured number: the persona's within ``tolerance`` of the firmware's."""

    tolerance: float


@dataclass(frozen=True)
class Differs:
    """The persona may answer otherwise: ``why``."""

    why: str


Rule = Exact | Within | Differs
NOT_IN_FIRMWARE = "(not in the firmware)"
"""A persona's field the firmware's transcript does not have (a parameter of the model's own)."""

_SIM = Differs("the identified model's own parameters (SIM_*): the firmware has none of them")
_COUNT = Differs("the persona serves the parameters it implements, not the firmware's whole list")
_RATE = Within(0.3)
_EVENTS = Differs(
    "PX4 1.16 reports arming and its checks as events, not STATUSTEXT: the persona says them as STATUSTEXT"
)
_MANUAL = Differs("manual modes need a pilot's sticks: the persona has no RC input")
_STREAMS = Differs(
    "the persona streams what a companion flies by at 10 Hz and the rest at about 1 Hz, not the firmware's "
    "own profile: a swarm's links and recordings would be many times larger; SET_MESSAGE_INTERVAL sets any rate"
)  # fmt: skip
_SLOW_RATE = Within(0.5)
"""A stream of about 1 Hz, counted over the dialogue's 10 s."""
_OTHERS = Differs("the firmware streams messages the persona does not emulate (its estimator, sensors and Remote ID)")
_PX4_FAILSAFE_TEXTS = Differs(
    "PX4 1.16 says a failsafe as events, whose STATUSTEXT fallbacks reach a lost link once it is back: "
    "the persona says it at once, in its own words"
)  # fmt: skip

_SETPOINTS: list[tuple[str, Rule]] = [
    ("setpoints.*speed_mps", Within(0.5)),
    ("setpoints.*descent_mps", Within(0.3)),
    ("setpoints.rtl.home_distance_m", Within(2.0)),
    ("setpoints.rtl.return_height_m", Within(1.5)),
    ("setpoints.*", Exact()),
]
"""Both families' setpoints dialogue: measured speeds, heights and distances within tolerances.
PX4's return height is its cone's at the distance flown, which the wall clock moves: PX4 SITL
returned at 4.0-4.7 m in five runs, the persona at 4.5-5.1 m (5.1 in CI on a clean clone)."""

RULES: dict[str, list[tuple[str, Rule]]] = {
    PX4: [
        ("heartbeat.rate_hz", _RATE),
        ("heartbeat.*", Exact()),
        ("autopilot_version.capabilities", Differs("the persona does not fly SET_ATTITUDE_TARGET")),
        ("autopilot_version.*", Exact()),
        ("parameters.count", _COUNT),
        ("parameters.SIM_*", _SIM),
        (
            "parameters.BAT1_CAPACITY",
            Differs(
                "the airframe's pack (5000 mAh) is the reference: PX4's -1 is 'unknown', and the persona's "
                "battery is drained by its capacity"
            ),
        ),  # fmt: skip
        (
            "parameters.MPC_TILTMAX_AIR",
            Differs(
                "the airframe is the reference: the identified model's velocity loop commands at most 35 deg, "
                "inside the identification's small-angle domain (PX4: 45)"
            ),
        ),  # fmt: skip
        ("parameters.*", Exact()),
        ("message_interval.rate_hz", Within(1.0)),
        ("message_interval.*", Exact()),
        ("bad_commands.*", Exact()),
        ("modes.POSCTL.*", _MANUAL),
        ("modes.ALTCTL.*", _MANUAL),
        ("modes.*", Exact()),
        ("arming.in_land.texts", _EVENTS),
        ("mission.far.start_texts", _EVENTS),
        ("arming.*", Exact()),
        ("takeoff.height_m", Within(0.3)),
        ("takeoff.*", Exact()),
        ("mission.*", Exact()),
        ("telemetry.HEARTBEAT_hz", _SLOW_RATE),
        ("telemetry.SYSTEM_TIME_hz", _SLOW_RATE),
        ("telemetry.MISSION_CURRENT_hz", _SLOW_RATE),
        ("telemetry.HOME_POSITION_hz", _SLOW_RATE),
        ("telemetry.BATTERY_STATUS_hz", _SLOW_RATE),
        ("telemetry.FENCE_STATUS_hz", Exact()),
        ("telemetry.others", _OTHERS),
        ("telemetry.*", _STREAMS),
        *_SETPOINTS,
        ("fence.breach.texts", _PX4_FAILSAFE_TEXTS),
        ("fence.breach.farthest_m", Within(4.0)),
        ("fence.*", Exact()),
        ("link_loss.*texts", _PX4_FAILSAFE_TEXTS),
        ("link_loss.lost.after_s", Within(10.0)),  # PX4 SITL: 17.3 to 26.2 s over five runs (see docs)
        ("link_loss.*", Exact()),
    ],
    ARDUPILOT: [
        ("heartbeat.rate_hz", Within(0.7)),
        (
            "heartbeat.boot_custom_mode",
            Differs("ArduCopter boots in STABILIZE, a manual mode: the persona boots in LOITER"),
        ),
        ("heartbeat.*", Exact()),
        (
            "autopilot_version.capabilities",
            Differs(
                "the persona flies neither attitude nor global setpoints, and has no terrain or compass calibration"
            ),
        ),  # fmt: skip
        ("autopilot_version.*", Exact()),
        ("parameters.count", _COUNT),
        ("parameters.SIM_*", _SIM),
        (
            "parameters.ANGLE_MAX",
            Differs("the airframe is the reference: the identified model's tilt limit, 35 deg (ArduCopter: 30)"),
        ),
        (
            "parameters.WPNAV_SPEED*",
            Differs(
                "the airframe is the reference: the identified model's cruise and climb (12 and 3 m/s against "
                "ArduCopter's 10 and 2.5)"
            ),
        ),  # fmt: skip
        ("parameters.*", Exact()),
        ("message_interval.rate_hz", Within(1.0)),
        ("message_interval.*", Exact()),
        ("bad_commands.*", Exact()),
        ("modes.STABILIZE.*", _MANUAL),
        ("modes.ALT_HOLD.*", _MANUAL),
        ("modes.BRAKE.custom_mode", Differs("not emulated yet: BRAKE is flown as LOITER, and reported so")),
        ("modes.*", Exact()),
        ("arming.*", Exact()),
        ("takeoff.height_m", Within(0.3)),
        ("takeoff.*", Exact()),
        ("mission.*", Exact()),
        ("telemetry.HEARTBEAT_hz", _SLOW_RATE),
        ("telemetry.FENCE_STATUS_hz", Exact()),
        ("telemetry.others", _OTHERS),
        ("telemetry.*", _STREAMS),
        *_SETPOINTS,
        ("fence.breach.farthest_m", Within(2.0)),
        ("fence.*", Exact()),
        ("link_loss.lost.after_s", Within(1.5)),
        ("link_loss.*", Exact()),
    ],
}
"""Each family's rules, the particular first."""


def rule_for(family: str, field: str) -> Rule | None:
    return next((rule for pattern, rule in RULES[family] if fnmatch.fnmatchcase(field, pattern)), None)


@dataclass(frozen=True)
class Finding:
    field: str
    persona: Any
    firmware: Any
    rule: Rule | None

    @property
    def failed(self) -> bool:
        """A field that no rule names, or that breaks its rule."""
        if self.rule is None:
            return True
        if isinstance(self.rule, Differs):
            return False
        if isinstance(self.rule, Within):
            return not _within(self.persona, self.firmware, self.rule.tolerance)
        return self.persona != self.firmware


def _within(a: Any, b: Any, tolerance: float) -> bool:
    if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in (a, b)):
        return a == b
    return math.isclose(a, b, rel_tol=0.0, abs_tol=tolerance)


def compare(family: str, persona: dict[str, dict], firmware: dict[str, dict]) -> list[Finding]:
    """Every field the persona or (but the parameter list) the firmware observed, with its rule.
    The firmware's parameters count only where the persona serves them: its list is the
    firmware's, the persona's the subset it implements."""
    findings = []
    for dialogue, observed in persona.items():
        theirs = firmware.get(dialogue, {})
        names = list(observed) + [k for k in theirs if k not in observed and dialogue != "parameters"]
        for name in names:
            field = f"{dialogue}.{name}"
            findings.append(
                Finding(field, observed.get(name), theirs.get(name, NOT_IN_FIRMWARE), rule_for(family, field))
            )
    return findings
