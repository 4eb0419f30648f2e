"""Guidance of the automatic modes (missions, returns): a velocity reference toward a point within
the persona's cruise speed, acceleration, climb and descent rates, and a landing's descent rate.

Plain arithmetic and ``contracts.portable`` math: the references feed the model, so they must be
the same on every CPU.
"""

from __future__ import annotations

import math

import numpy as np

from contracts import portable
from vehicles.autopilot.settings import AutopilotSettings


def toward(
    here: np.ndarray,
    target: np.ndarray,
    speed: float,
    settings: AutopilotSettings,
    previous_xy: tuple[float, float],
    dt_s: float,
) -> np.ndarray:
    """Velocity reference (3,) NED toward ``target`` from ``here`` (both (3,), m).

    Position error times the hold gains, the horizontal part at most ``speed`` and changing from
    ``previous_xy`` (the last reference) by at most ``cruise_accel * dt_s``; the vertical part
    within ``auto_climb`` up and ``auto_descent`` down.
    """
    s = settings
    vn = s.position_gain * float(target[0] - here[0])
    ve = s.position_gain * float(target[1] - here[1])
    vn, ve = _clip_norm(vn, ve, speed)
    dn, de = _clip_norm(vn - previous_xy[0], ve - previous_xy[1], s.cruise_accel * dt_s)
    vd = min(max(s.altitude_gain * float(target[2] - here[2]), -s.auto_climb), s.auto_descent)
    return np.array([previous_xy[0] + dn, previous_xy[1] + de, vd])


def descent_rate(height_m: float, settings: AutopilotSettings) -> float:
    """A landing's descent, m/s: ``auto_descent`` above ``land_alt1_m``, ``land_speed`` below
    ``land_alt2_m``, linear in between (PX4's rule; ArduPilot's two heights are one)."""
    s = settings
    fast, slow = max(s.auto_descent, s.land_speed), s.land_speed
    if height_m >= s.land_alt1_m:
        return fast
    if height_m <= s.land_alt2_m or s.land_alt1_m <= s.land_alt2_m:
        return slow
    share = (height_m - s.land_alt2_m) / (s.land_alt1_m - s.land_alt2_m)
    return slow + share * (fast - slow)


def px4_return_height(distance_m: float, height_m: float, settings: AutopilotSettings) -> float:
    """The height (m above the return point) PX4 returns at from ``distance_m`` away (horizontal)
    and ``height_m`` up: RTL_RETURN_ALT, or within RTL_MIN_DIST the cone of RTL_CONE_ANG, never
    below 2 NAV_ACC_RAD outside the acceptance radius, and never a descent (PX4 v1.16.2,
    ``RTL::calculate_return_alt_from_cone_half_angle``)."""
    s = settings
    highest = s.rtl_alt_m
    if s.rtl_cone_angle_deg <= 0:
        return max(height_m, highest)
    if distance_m <= s.acceptance_radius_m:
        height = 2.0 * distance_m
    else:
        height = highest
        if distance_m <= s.rtl_min_dist_m:
            half_angle = math.radians(min(max(float(s.rtl_cone_angle_deg), 1.0), 89.0))
            height = min(distance_m * portable.cos(half_angle) / portable.sin(half_angle), height)
        height = max(height, 2.0 * s.acceptance_radius_m)
    return height_m if height < height_m else min(height, highest)


def ardupilot_return_height(distance_m: float, height_m: float, settings: AutopilotSettings) -> float:
    """The height (m above home) ArduCopter returns at from ``distance_m`` away and ``height_m``
    up: RTL_ALT, or where it is if higher, lowered near home to RTL_CONE_SLOPE times the distance
    but never below where it is (ArduCopter 4.7, ``ModeRTL::compute_return_target``)."""
    lowest = max(RTL_ALT_MIN_M, height_m)
    height = max(settings.rtl_alt_m, lowest)
    if settings.rtl_cone_slope >= RTL_MIN_CONE_SLOPE:
        height = min(height, max(distance_m * settings.rtl_cone_slope, lowest))
    return height


def avoid_circle_fence(
    velocity: np.ndarray, offset_ne: tuple[float, float], radius_m: float, margin_m: float, settings: AutopilotSettings
) -> np.ndarray:
    """ArduCopter's avoidance of its circle fence in GUIDED velocity control, in radial form
    (``AC_Avoid::adjust_velocity_circle_fence``, slide): the outward part of the horizontal
    velocity (3,) at ``offset_ne`` from home is limited to the speed that stops FENCE_MARGIN
    inside the fence under PSC_POSXY_P and WPNAV_ACCEL (its sqrt controller); the part along the
    fence is kept. Outside the fence, or with nothing to avoid, the velocity as it is."""
    north, east = offset_ne
    distance = portable.hypot(north, east)
    room = radius_m - margin_m - distance
    if distance == 0.0 or distance > radius_m or margin_m > radius_m:
        return velocity
    out_n, out_e = north / distance, east / distance
    outward = float(velocity[0]) * out_n + float(velocity[1]) * out_e
    limit = _sqrt_controller(max(room, 0.0), settings.position_gain, settings.cruise_accel)
    if outward <= limit:
        return velocity
    adjusted = np.array(velocity, dtype=np.float64)
    adjusted[0] -= (outward - limit) * out_n
    adjusted[1] -= (outward - limit) * out_e
    return adjusted


def _sqrt_controller(error: float, p: float, accel: float) -> float:
    """ArduPilot's sqrt controller: the speed that closes ``error`` (m) under gain ``p`` (1/s)
    and deceleration ``accel`` (m/s^2), linear near zero."""
    if p <= 0.0:
        return math.sqrt(2.0 * accel * error)
    linear = accel / (p * p)
    return error * p if error <= linear else math.sqrt(2.0 * accel * (error - linear / 2.0))


RTL_ALT_MIN_M, RTL_MIN_CONE_SLOPE = 0.3, 0.5
"""ArduCopter's lowest return height and shallowest cone (its config.h)."""


def _clip_norm(x: float, y: float, limit: float) -> tuple[float, float]:
    norm = portable.hypot(x, y)
    if norm <= limit or norm == 0.0:
        return x, y
    k = limit / norm
    return x * k, y * k


__all__ = ["descent_rate", "toward"]
