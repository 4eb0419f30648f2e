"""Parameters of the identified multirotor model, with their sources.

Structure and values: the reference paper (Azzam, Boiko, Zweiri, *Swarm Cooperative Navigation
Using Centralized Training and Decentralized Execution*, Drones 2023, 7, 193, sec. 2.5, eq. 9-13)
and the public DNN-MRFT identification code of the same group (repository
MChehadeh/DNN_system_ID), whose cascaded test uses the attitude and lateral plants below as
ground truth. Values that neither source gives are marked *assumed* and chosen to be PX4-like.

All units SI: seconds, metres, radians, kilograms. "Command" units are normalized: the attitude
command is the propulsion input of the identified SOIPTD plant, the thrust command is total
thrust divided by the hover thrust of the nominal (payload-free) vehicle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace

GRAVITY = 9.80665
"""Standard gravity, m/s^2."""


@dataclass(frozen=True)
class AttitudeParams:
    """One tilt axis: K e^{-tau s} / (s (T_prop s + 1)(T_drag s + 1)), command -> angle (rad).

    Source: DNN_system_ID, "attitude, ground truth of the cascaded test".
    """

    gain: float = 50.0
    """K, rad/s^2 of angular acceleration per unit command, at steady rate: rad/s per command."""
    delay_s: float = 0.0180
    """tau: propulsion transport delay."""
    propulsion_tc_s: float = 0.0254
    """T_prop: first-order time constant of the propulsion."""
    drag_tc_s: float = 0.2556
    """T_drag: rotational drag time constant."""


@dataclass(frozen=True)
class LateralParams:
    """One lateral axis: K e^{-tau s} / (s (T s + 1)), tilt (rad) -> position (m).

    Source: DNN_system_ID, "lateral position, same test". With linear drag ``v' = a theta - v / T``
    the steady gain is ``K = a T``; the payload scales ``T`` (drag time constant = mass / drag
    coefficient) and with it ``K``, keeping ``a`` (m/s^2 per rad) fixed.
    """

    gain: float = 50.0
    """K at the nominal mass: m/s of steady speed per rad of tilt."""
    delay_s: float = 0.0223
    """tau: delay from tilt to lateral motion (the paper's sensor delay tau_out)."""
    drag_tc_s: float = 6.0
    """T at the nominal mass."""


@dataclass(frozen=True)
class VerticalParams:
    """Thrust command -> climb: first-order propulsion with delay, then ``v' = g (m0/m) f - g - v/T``.

    The propulsion is the attitude plant's (same motors). The drag time constant is *assumed*
    equal to the identified lateral one (neither source identifies the vertical axis).
    """

    delay_s: float = 0.0180
    propulsion_tc_s: float = 0.0254
    drag_tc_s: float = 6.0
    """T at the nominal mass; scales with mass like the lateral one."""
    max_thrust: float = 2.0
    """Largest thrust command (thrust-to-weight ratio of the nominal vehicle), *assumed*."""


@dataclass(frozen=True)
class YawParams:
    """Yaw: first-order rate response, integrated to heading (*assumed*, "yaw simple")."""

    rate_tc_s: float = 0.08
    angle_gain: float = 2.8
    """P gain heading error -> rate reference, 1/s (PX4 MC_YAW_P default)."""
    max_rate: float = math.radians(200.0)
    """PX4 MC_YAWRATE_MAX default."""


@dataclass(frozen=True)
class Gains:
    """Controller gains. Derived by ``python -m vehicles.dynamics.tuning`` (MRFT on this model); the test
    ``tests/test_tuning.py`` re-runs the experiment and checks these numbers.
    """

    tilt_kp: float = 0.882544245459722
    """Attitude PD: command per rad of tilt error."""
    tilt_kd: float = 0.10779748431743227
    """Attitude PD: command per rad/s of tilt rate (derivative on the measured rate)."""
    velocity_kp: float = 0.4806596612251708
    """Horizontal velocity PI: rad of tilt per m/s of velocity error."""
    velocity_ti_s: float = 1.496
    """Horizontal velocity PI integral time."""
    climb_kp: float = 1.540284529248087
    """Vertical velocity PI: thrust command per m/s."""
    climb_ti_s: float = 0.44
    """Vertical velocity PI integral time."""


@dataclass(frozen=True)
class Limits:
    """Limits of the velocity controller (PX4 defaults where PX4 has the parameter)."""

    max_tilt: float = math.radians(35.0)
    """Largest tilt the velocity loop commands (PX4 MPC_TILTMAX_AIR is 45 deg)."""
    max_speed: float = 12.0
    """Largest horizontal speed reference, m/s (PX4 MPC_XY_VEL_MAX)."""
    max_climb: float = 3.0
    """Largest climb rate, m/s (PX4 MPC_Z_VEL_MAX_UP)."""
    max_descent: float = 1.5
    """Largest descent rate, m/s (PX4 MPC_Z_VEL_MAX_DN)."""


@dataclass(frozen=True)
class Disturbances:
    """Wind and sensor noise, off by default; drawn from ``seed``."""

    wind_ned: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Mean wind velocity, NED, m/s."""
    gust_std: float = 0.0
    """Standard deviation of the gusts (Ornstein-Uhlenbeck), m/s."""
    gust_tc_s: float = 2.0
    """Correlation time of the gusts."""
    position_noise_std: float = 0.0
    """Noise on measured position, m."""
    velocity_noise_std: float = 0.0
    """Noise on measured velocity, m/s."""
    attitude_noise_std: float = 0.0
    """Noise on measured roll/pitch/yaw, rad."""
    seed: int = 0

    @property
    def wind_enabled(self) -> bool:
        return self.gust_std > 0.0 or any(w != 0.0 for w in self.wind_ned)

    @property
    def noise_enabled(self) -> bool:
        return max(self.position_noise_std, self.velocity_noise_std, self.attitude_noise_std) > 0


@dataclass(frozen=True)
class VehicleParams:
    """Everything the model needs. ``dt`` is the internal physics/controller step."""

    mass_kg: float = 1.4
    """Nominal mass without payload (DNN_system_ID's nonlinear reference quad)."""
    dt: float = 0.01
    """Internal step, s (the reference code's Ts = 0.01 s); the model is exact at any step."""
    attitude: AttitudeParams = field(default_factory=AttitudeParams)
    lateral: LateralParams = field(default_factory=LateralParams)
    vertical: VerticalParams = field(default_factory=VerticalParams)
    yaw: YawParams = field(default_factory=YawParams)
    gains: Gains = field(default_factory=Gains)
    limits: Limits = field(default_factory=Limits)
    disturbances: Disturbances = field(default_factory=Disturbances)

    def __post_init__(self) -> None:
        for group in (self, self.attitude, self.lateral, self.vertical, self.yaw, self.limits):
            for f in fields(group):
                value = getattr(group, f.name)
                if isinstance(value, float) and not (math.isfinite(value) and value > 0):
                    raise ValueError(f"{type(group).__name__}.{f.name} must be finite and > 0, got {value}")

    def with_gains(self, gains: Gains) -> VehicleParams:
        return replace(self, gains=gains)
