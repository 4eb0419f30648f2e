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
``Frame.unmix`` the first. For ArduPilot's frames the four columns are orthogonal, so the least
squares inverse is one projection per column, exact while no motor saturates.

Motor i is servo output i (``SERVOi_FUNCTION`` = Motor i, ArduPilot's default for a copter).

PX4 describes its rotors by geometry instead (``CA_ROTORi_PX``, ``_PY``, ``_KM``: position
forward and right of the centre, and the moment ratio, positive for a counter-clockwise
propeller). ``px4_frame`` turns that into the same factors, each column scaled the way
ArduPilot scales its own: the roll factor from ``-PY``, the pitch factor from ``PX``, the yaw
factor from the sign of ``KM``. The efforts are then physical: the same thrusts give the same
efforts whichever firmware asked for them. An asymmetric frame (PX4's Iris) has columns that are
not orthogonal; ``unmix`` then solves the least squares problem in full.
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
    """A multirotor frame: the roll, pitch and yaw factor of each motor, as a firmware's mixer
    uses them (``ardupilot_frame`` and ``px4_frame`` make one).

    Args:
        name: how scenarios and the command line name it (``quad-x``).
        factors: (3, M) the roll, pitch and yaw factor of motor 1, 2, ..., each row's largest 0.5.
    """

    def __init__(self, name: str, factors: np.ndarray) -> None:
        self.name = name
        self.factors = factors
        """(3, M): the roll, pitch and yaw factor of each motor."""
        self._rows, self._norms, self._inverse = _projections(name, [[1.0] * factors.shape[1], *factors.tolist()])

    @property
    def count(self) -> int:
        return int(self.factors.shape[1])

    def unmix(self, thrusts: Iterable[float]) -> Mix:
        """The mix that gives the motors' thrusts (M,), each 0 to 1; the least squares one where a
        motor saturated."""
        t = [float(x) for x in thrusts]
        if self._inverse is not None:
            throttle, roll, pitch, yaw = (_dot(row, t) for row in self._inverse)
            return Mix(throttle, roll, pitch, yaw)
        roll, pitch, yaw = (_dot(row, t) / n for row, n in zip(self._rows, self._norms))
        return Mix(_dot([1.0] * len(t), t) / len(t), roll, pitch, yaw)

    def mix(self, m: Mix) -> np.ndarray:
        """(M,) the thrusts that ArduPilot's mixer makes of ``m`` (unclipped): for tests and docs."""
        return m.throttle + m.roll * self.factors[0] + m.pitch * self.factors[1] + m.yaw * self.factors[2]


def _projections(name: str, rows: list[list[float]]) -> tuple[list[list[float]], list[float], list[list[float]] | None]:
    """The roll, pitch and yaw rows and their squared norms when the four rows (collective
    first) are orthogonal, with no inverse; else the rows of the least squares inverse
    ``(A A^T)^-1 A`` too. ``ValueError`` when the efforts cannot be told apart."""
    orthogonal = all(abs(_dot(rows[i], rows[j])) <= 1e-9 for i in range(4) for j in range(i + 1, 4))
    norms = [_dot(r, r) for r in rows[1:]]
    if orthogonal:
        return rows[1:], norms, None
    gram = [[_dot(a, b) for b in rows] for a in rows]
    inverse = _inverse(gram, name)
    motors = len(rows[0])
    projection = [[_dot(inverse[i], [rows[k][m] for k in range(4)]) for m in range(motors)] for i in range(4)]
    return rows[1:], norms, projection


def _inverse(a: list[list[float]], name: str) -> list[list[float]]:
    """The inverse of the square matrix ``a`` by Gauss-Jordan elimination with partial pivoting, in
    a fixed order of plain operations (no LAPACK: the same bits on every CPU)."""
    n = len(a)
    m = [list(row) + [1.0 if i == j else 0.0 for j in range(n)] for i, row in enumerate(a)]
    for col in range(n):
        pivot = max(range(col, n), key=lambda r: abs(m[r][col]))
        if abs(m[pivot][col]) < 1e-12:
            raise ValueError(f"frame {name}: its motors cannot tell roll, pitch, yaw and thrust apart")
        m[col], m[pivot] = m[pivot], m[col]
        p = m[col][col]
        m[col] = [x / p for x in m[col]]
        for r in range(n):
            if r != col and m[r][col] != 0.0:
                f = m[r][col]
                m[r] = [x - f * y for x, y in zip(m[r], m[col])]
    return [row[n:] for row in m]


@dataclass(frozen=True)
class Px4Rotor:
    """One rotor of PX4's control allocation (``CA_ROTORi_*``), pointing up."""

    px: float
    """``CA_ROTORi_PX``: forward of the centre, m."""
    py: float
    """``CA_ROTORi_PY``: right of the centre, m."""
    km: float
    """``CA_ROTORi_KM``: moment ratio; positive for a counter-clockwise propeller."""


PX4_IRIS = (
    Px4Rotor(0.1515, 0.245, 0.05),
    Px4Rotor(-0.1515, -0.1875, 0.05),
    Px4Rotor(0.1515, -0.245, -0.05),
    Px4Rotor(-0.1515, 0.1875, -0.05),
)
"""PX4's Iris quadrotor (airframes ``10015``-``10017``: gazebo-classic, none and jMAVSim), as
``CA_ROTOR0`` to ``CA_ROTOR3`` of PX4 v1.16 set it; motor i is output i + 1 (``PWM_MAIN_FUNCi``
= Motor i)."""


def _scaled(columns: np.ndarray, name: str) -> np.ndarray:
    """Each row scaled to its largest factor ``RPY_FACTOR_MAX`` (``normalise_rpy_factors``)."""
    columns[np.abs(columns) < 1e-9] = 0.0
    peak = np.abs(columns).max(axis=1, keepdims=True)
    if not (peak > 0).all():
        raise ValueError(f"frame {name}: no motor acts on one of roll, pitch or yaw")
    return columns * (RPY_FACTOR_MAX / peak)


def ardupilot_frame(name: str, motors: tuple[tuple[float, float], ...]) -> Frame:
    """The frame of ArduPilot's ``AP_MotorsMatrix``: ``motors`` are (angle in degrees clockwise
    from the nose, ``CCW`` or ``CW``) of motor 1, 2, ..."""
    angles = np.radians(np.array([a for a, _ in motors], dtype=np.float64))
    cos = portable.ufunc("cos")
    columns = np.stack([cos(angles + portable.HALF_PI), cos(angles), np.array([s for _, s in motors])])
    return Frame(name, _scaled(columns, name))


def px4_frame(name: str, rotors: tuple[Px4Rotor, ...]) -> Frame:
    """The frame of PX4's rotors, in ArduPilot's scale: roll from ``-PY``, pitch from ``PX``, yaw
    from the spin (the sign of ``KM``)."""
    columns = np.array(
        [[-r.py for r in rotors], [r.px for r in rotors], [CCW if r.km > 0 else CW for r in rotors]], dtype=np.float64
    )
    return Frame(name, _scaled(columns, name))


FRAMES = {
    f.name: f
    for f in (
        ardupilot_frame("quad-x", ((45, CCW), (-135, CCW), (-45, CW), (135, CW))),
        ardupilot_frame("quad-plus", ((90, CCW), (-90, CCW), (0, CW), (180, CW))),
        ardupilot_frame("hexa-x", ((90, CW), (-90, CCW), (-30, CW), (150, CCW), (30, CCW), (-150, CW))),
        ardupilot_frame("hexa-plus", ((0, CW), (180, CCW), (-120, CW), (60, CCW), (-60, CCW), (120, CW))),
        px4_frame("px4-iris", PX4_IRIS),
    )
}
"""Frames by name, their motors in their firmware's order (ArduPilot's ``AP_MotorsMatrix::setup_*_matrix``,
PX4's ``CA_ROTORi``)."""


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
