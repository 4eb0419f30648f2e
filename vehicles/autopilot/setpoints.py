"""Validation of SET_POSITION_TARGET_LOCAL_NED: which masks and frames a vehicle implements.

Implemented: velocity (MAVSDK 2503 / 1479, ArduPilot 3527), position (3576), position with
velocity feed-forward, each with yaw, yaw rate or neither. Refused, with the reason: force or
acceleration setpoints, partial axes, frames the persona does not take, non-finite or absurd
values. Speeds within reason are accepted and limited by the velocity controller.
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from vehicles.autopilot.flight import Setpoint, setpoint_to_ned
from vehicles.autopilot.personas import Persona

POSITION_BITS = 0b000000000111
VELOCITY_BITS = 0b000000111000
ACCELERATION_BITS = 0b000111000000
FORCE_BIT = 0b001000000000
YAW_BIT = 0b010000000000
YAW_RATE_BIT = 0b100000000000
MAX_ABS_POSITION_M = 1.0e6
MAX_ABS_VELOCITY = 1.0e3


def _axes(mask: int, bits: int) -> bool | None:
    """True: all three used; False: all ignored; None: partial."""
    ignored = mask & bits
    if ignored == 0:
        return True
    return False if ignored == bits else None


MAX_ABS_YAW = 2.0 * math.pi
"""rad: a heading beyond one turn either way is refused (PX4's yaw setpoints are wrapped headings;
a huge one would lose every bit of its fraction)."""
MAX_ABS_YAW_RATE = 2.0 * math.pi
"""rad/s: beyond a turn a second is not a rate a multirotor flies (PX4's MPC_YAWRAUTO_MAX is 45 deg/s)."""


def _triple(v: np.ndarray) -> tuple[float, float, float]:
    return float(v[0]), float(v[1]), float(v[2])


class SetpointRefused(ValueError):
    """A SET_POSITION_TARGET_LOCAL_NED the vehicle does not fly; the message is the reason, as the
    vehicle says it in a STATUSTEXT."""


def parse_setpoint(msg: mavlink.MAVLink_message, persona: Persona, here: np.ndarray, yaw: float) -> Setpoint:
    """The message's ``Setpoint`` in local NED; ``SetpointRefused`` with the reason otherwise."""
    mask = msg.type_mask
    if msg.coordinate_frame not in persona.setpoint_frames:
        raise SetpointRefused(f"setpoint frame {msg.coordinate_frame} unsupported")
    if (mask & ACCELERATION_BITS) != ACCELERATION_BITS:  # FORCE_BIT matters only with them, in both firmwares
        raise SetpointRefused(f"setpoint type_mask {mask}: accel/force unsupported")
    pos_used, vel_used = _axes(mask, POSITION_BITS), _axes(mask, VELOCITY_BITS)
    if pos_used is None or vel_used is None or not (pos_used or vel_used):
        raise SetpointRefused(f"setpoint type_mask {mask} unsupported")
    pos_xyz = (float(msg.x), float(msg.y), float(msg.z)) if pos_used else ()
    vel_xyz = (float(msg.vx), float(msg.vy), float(msg.vz)) if vel_used else ()
    yaw_sp = None if mask & YAW_BIT else float(msg.yaw)
    rate_sp = None if mask & YAW_RATE_BIT else float(msg.yaw_rate)
    if yaw_sp is not None:
        rate_sp = None  # both given: the heading wins, as in PX4
    scalars = [v for v in (yaw_sp, rate_sp) if v is not None]
    if not all(math.isfinite(v) for v in (*pos_xyz, *vel_xyz, *scalars)):
        raise SetpointRefused("setpoint with NaN/inf ignored")
    if any(abs(v) > MAX_ABS_POSITION_M for v in pos_xyz) or any(abs(v) > MAX_ABS_VELOCITY for v in vel_xyz):
        raise SetpointRefused("setpoint out of range ignored")
    pos = np.array(pos_xyz, dtype=np.float64) if pos_used else None
    vel = np.array(vel_xyz, dtype=np.float64) if vel_used else None
    if yaw_sp is not None and abs(yaw_sp) > MAX_ABS_YAW:
        raise SetpointRefused(f"setpoint yaw {yaw_sp:g} rad outside [-2 pi, 2 pi] ignored")
    if rate_sp is not None and abs(rate_sp) > MAX_ABS_YAW_RATE:
        raise SetpointRefused(f"setpoint yaw_rate {rate_sp:g} rad/s outside +-{MAX_ABS_YAW_RATE:g} ignored")
    pos_ned, vel_ned = setpoint_to_ned(msg.coordinate_frame, pos, vel, here, yaw)
    return Setpoint(
        position=None if pos_ned is None else _triple(pos_ned),
        velocity=None if vel_ned is None else _triple(vel_ned),
        yaw=yaw_sp,
        yaw_rate=rate_sp,
        frame=msg.coordinate_frame,
        type_mask=mask,
    )
