"""ArduPilot's motor outputs back into what the identified model takes: the mixer inverted.

ArduCopter's attitude controller asks for a collective thrust and roll, pitch and yaw efforts,
and its mixer (``AP_MotorsMatrix``) turns them into one thrust per motor::

    thrust_i = throttle + roll_i * roll + pitch_i * pitch + yaw_i * yaw

with each motor's factors from its angle (degrees clockwise from the nose) and its spin:
``roll_i = cos(angle + 90)``, ``pitch_i = cos(angle)``, ``yaw_i`` +1 for a counter-clockwise
propeller and -1 for a clockwise one, each column scaled so that its largest factor is 0.5
(``normalise_rpy_factors``). The thrusts then pass through the thrust curve (``MOT_THST_EXPO``)
and the spin range (``MOT_SPIN_MIN``/``MAX``) to the PWM of each output.

``MotorCurve`` undoes the second step (PWM -> thrust, 0 to 1 of the motor's most) and
``Frame.unmix`` the first. For the frames here the four columns are orthogonal, so the least
squares inverse is one projection per column, exact while no motor saturates.

Motor i is servo output i (``SERVOi_FUNCTION`` = Motor i, ArduPilot's default for a copter).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from contracts import portable

RPY_FACTOR_MAX = 0.5
"""ArduPilot scales each of the roll, pitch and yaw columns to this largest factor."""
CCW, CW = 1.0, -1.0
"""Yaw factors of a propeller turning counter-clockwise and clockwise (seen from above)."""


@dataclass(frozen=True)
class Mix:
    """What a frame's motors ask of the vehicle: collective thrust (0 to 1 of all motors at
    their most) and the normalized roll, pitch and yaw efforts of ArduPilot's mixer (right,
    nose up and clockwise from above positive)."""

    throttle: float
    roll: float
    pitch: float
    yaw: float


def _dot(a: list[float], b: list[float]) -> float:
    """Sum of products in index order: the same bits on every CPU (no BLAS)."""
    acc = 0.0
    for x, y in zip(a, b):
        acc += x * y
    return acc


class Frame:
    """A multirotor frame as ArduPilot's ``AP_MotorsMatrix`` lays it out.

    Args:
        name: how scenarios and the command line name it (``quad-x``).
        motors: (angle in degrees clockwise from the nose, ``CCW`` or ``CW``) of motor 1, 2, ...
    """

    def __init__(self, name: str, motors: tuple[tuple[float, float], ...]) -> None:
        self.name = name
        self.motors = motors
        angles = np.radians(np.array([a for a, _ in motors], dtype=np.float64))
        cos = portable.ufunc("cos")
        columns = np.stack([cos(angles + portable.HALF_PI), cos(angles), np.array([s for _, s in motors])])
        columns[np.abs(columns) < 1e-9] = 0.0
        self.factors = columns * (RPY_FACTOR_MAX / np.abs(columns).max(axis=1, keepdims=True))
        """(3, M): the roll, pitch and yaw factor of each motor."""
        rows = [[1.0] * len(motors), *self.factors.tolist()]
        for i in range(4):
            for j in range(i + 1, 4):
                if abs(_dot(rows[i], rows[j])) > 1e-9:
                    raise ValueError(f"frame {name}: the mixer's columns are not orthogonal")
        self._rows = rows[1:]
        self._norms = [_dot(r, r) for r in self._rows]

    @property
    def count(self) -> int:
        return len(self.motors)

    def unmix(self, thrusts: Iterable[float]) -> Mix:
        """The mix that gives the motors' thrusts (M,), each 0 to 1; the least squares one where a
        motor saturated."""
        t = [float(x) for x in thrusts]
        roll, pitch, yaw = (_dot(row, t) / n for row, n in zip(self._rows, self._norms))
        return Mix(_dot([1.0] * len(t), t) / len(t), roll, pitch, yaw)

    def mix(self, m: Mix) -> np.ndarray:
        """(M,) the thrusts that ArduPilot's mixer makes of ``m`` (unclipped): for tests and docs."""
        return m.throttle + m.roll * self.factors[0] + m.pitch * self.factors[1] + m.yaw * self.factors[2]


FRAMES = {
    f.name: f
    for f in (
        Frame("quad-x", ((45, CCW), (-135, CCW), (-45, CW), (135, CW))),
        Frame("quad-plus", ((90, CCW), (-90, CCW), (0, CW), (180, CW))),
        Frame("hexa-x", ((90, CW), (-90, CCW), (-30, CW), (150, CCW), (30, CCW), (-150, CW))),
        Frame("hexa-plus", ((0, CW), (180, CCW), (-120, CW), (60, CCW), (-60, CCW), (120, CW))),
    )
}
"""Frames by name, their motors in ArduPilot's order (``AP_MotorsMatrix::setup_*_matrix``)."""


@dataclass(frozen=True)
class MotorCurve:
    """PWM -> thrust of one motor, the curve ArduPilot linearizes with the same parameters, so that
    its thrust demand is the thrust the model gets. Defaults: ArduCopter's."""

    pwm_min: float = 1000.0
    """MOT_PWM_MIN, us."""
    pwm_max: float = 2000.0
    """MOT_PWM_MAX, us."""
    spin_min: float = 0.15
    """MOT_SPIN_MIN: the output (0 to 1 of the PWM range) at zero thrust while flying."""
    spin_max: float = 0.95
    """MOT_SPIN_MAX: the output at full thrust."""
    expo: float = 0.65
    """MOT_THST_EXPO: thrust = (1 - expo) x + expo x^2 of the spin x (0 to 1)."""

    def __post_init__(self) -> None:
        if not (self.pwm_min < self.pwm_max and 0 <= self.spin_min < self.spin_max <= 1 and 0 <= self.expo <= 1):
            raise ValueError("motor curve: need pwm_min < pwm_max, 0 <= spin_min < spin_max <= 1, 0 <= expo <= 1")

    def thrust(self, pwm: Iterable[float]) -> list[float]:
        """Thrust 0 to 1 of each motor's most, for each motor's PWM in us; 0 below the spin range
        (a disarmed or idling motor), 1 above it. Scalars: a frame has a handful of motors."""
        out = []
        for p in pwm:
            spin = ((p - self.pwm_min) / (self.pwm_max - self.pwm_min) - self.spin_min) / (
                self.spin_max - self.spin_min
            )
            spin = 0.0 if not spin > 0.0 else min(spin, 1.0)  # NaN -> 0
            out.append((1.0 - self.expo) * spin + self.expo * spin * spin)
        return out

    def pwm(self, thrust: np.ndarray) -> np.ndarray:
        """(M,) the PWM that gives ``thrust`` (M,), 0 to 1: ArduPilot's linearization."""
        t = np.clip(np.asarray(thrust, dtype=np.float64), 0.0, 1.0)
        e = self.expo
        spin = t if e == 0 else ((e - 1.0) + np.sqrt((1.0 - e) ** 2 + 4.0 * e * t)) / (2.0 * e)
        out = self.spin_min + (self.spin_max - self.spin_min) * spin
        return self.pwm_min + out * (self.pwm_max - self.pwm_min)
