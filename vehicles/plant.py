"""The open-loop plant: six exactly discretized, delayed linear channels stepped as one array.

Every array is batched: ``batch`` is the leading shape ``(environments, vehicles)`` (or any
shape). The state is ``(*batch, 3, 6)``: three state slots (channels with two states leave the
third at zero), then the six channels ``Ch``, so that every operation works on rows of six
contiguous numbers. The channels, their state slots and their delayed inputs:

==========================  ===========================================  ========================
channel                     state slots                                  input
==========================  ===========================================  ========================
``TILT_N``, ``TILT_E``      ``Tilt.F`` propulsion, ``RATE``, ``ANGLE``     attitude command
``LAT_N``, ``LAT_E``        ``Lateral.VEL``, ``POS``                       tilt angle (rad)
``VERT``                    ``Vertical.F`` thrust, ``VEL`` climb, ``ALT``  thrust / nominal hover
``YAW``                     ``Yaw.RATE``, ``ANGLE``                        yaw-rate reference
==========================  ===========================================  ========================

Tilt N is the tilt that accelerates the vehicle north (a nose-down pitch when it faces north);
the paper's geometric attitude controller makes each axis its own linear channel. The channels
are independent here: ``vehicles.model`` closes the loops and feeds each tilt angle to its
lateral channel. Lateral and vertical matrices depend on the mass (drag time constant,
thrust-to-acceleration gain); while every vehicle has the same mass the matrices are shared
(``(6, 3, 3)``), otherwise they are per vehicle (``(*batch, 6, 3, 3)``); ``step`` uses them
as columns ``(…, 3 slots, 6 channels)``.
"""

from __future__ import annotations

import numpy as np

from vehicles.lti import DelayLine, DelaySplit, Discretized, FloatArray, discretize
from vehicles.params import GRAVITY, VehicleParams


class Ch:
    """Channel indices."""

    TILT_N, TILT_E, LAT_N, LAT_E, VERT, YAW = range(6)
    TILT = slice(0, 2)
    LAT = slice(2, 4)
    COUNT = 6


class Tilt:
    F, RATE, ANGLE = 0, 1, 2


class Lateral:
    VEL, POS = 0, 1


class Vertical:
    F, VEL, ALT = 0, 1, 2


class Yaw:
    RATE, ANGLE = 0, 1


SLOTS = 3
"""State slots per channel."""


def tilt_matrices(p: VehicleParams) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Continuous (A, b, e) of one tilt axis: K / (s (T_prop s + 1)(T_drag s + 1))."""
    att = p.attitude
    a = np.zeros((SLOTS, SLOTS))
    a[Tilt.F, Tilt.F] = -1.0 / att.propulsion_tc_s
    a[Tilt.RATE, Tilt.F] = att.gain / att.drag_tc_s
    a[Tilt.RATE, Tilt.RATE] = -1.0 / att.drag_tc_s
    a[Tilt.ANGLE, Tilt.RATE] = 1.0
    b = np.zeros(SLOTS)
    b[Tilt.F] = 1.0 / att.propulsion_tc_s
    return a, b, np.zeros(SLOTS)


def lateral_matrices(p: VehicleParams, mass_ratio: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Continuous (A, b, e) of one lateral axis; ``e`` multiplies the wind speed.

    ``v' = (K theta - (v - w)) / T`` with ``T = T0 m/m0`` and ``K = K0 m/m0``: the acceleration
    per radian of tilt ``K/T`` does not depend on the mass, the drag deceleration does.
    """
    lat = p.lateral
    t, k = lat.drag_tc_s * mass_ratio, lat.gain * mass_ratio
    a = np.zeros((SLOTS, SLOTS))
    a[Lateral.VEL, Lateral.VEL] = -1.0 / t
    a[Lateral.POS, Lateral.VEL] = 1.0
    b = np.zeros(SLOTS)
    b[Lateral.VEL] = k / t
    e = np.zeros(SLOTS)
    e[Lateral.VEL] = 1.0 / t
    return a, b, e


def vertical_matrices(p: VehicleParams, mass_ratio: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Continuous (A, b, e) of the vertical axis; ``e`` multiplies the (upward) wind speed.

    ``f' = (u - f) / T_prop``; ``v' = g f / (m/m0) - g - (v - w) / T``: the same thrust lifts a
    heavier vehicle less, and the drag time constant grows with the mass. Gravity is the
    channel's drift (``Plant.drift``).
    """
    vert = p.vertical
    t = vert.drag_tc_s * mass_ratio
    a = np.zeros((SLOTS, SLOTS))
    a[Vertical.F, Vertical.F] = -1.0 / vert.propulsion_tc_s
    a[Vertical.VEL, Vertical.F] = GRAVITY / mass_ratio
    a[Vertical.VEL, Vertical.VEL] = -1.0 / t
    a[Vertical.ALT, Vertical.VEL] = 1.0
    b = np.zeros(SLOTS)
    b[Vertical.F] = 1.0 / vert.propulsion_tc_s
    e = np.zeros(SLOTS)
    e[Vertical.VEL] = 1.0 / t
    return a, b, e


def yaw_matrices(p: VehicleParams) -> tuple[FloatArray, FloatArray, FloatArray]:
    a = np.zeros((SLOTS, SLOTS))
    a[Yaw.RATE, Yaw.RATE] = -1.0 / p.yaw.rate_tc_s
    a[Yaw.ANGLE, Yaw.RATE] = 1.0
    b = np.zeros(SLOTS)
    b[Yaw.RATE] = 1.0 / p.yaw.rate_tc_s
    return a, b, np.zeros(SLOTS)


def delays(p: VehicleParams) -> tuple[float, ...]:
    """Input delay of each channel, s."""
    return (p.attitude.delay_s,) * 2 + (p.lateral.delay_s,) * 2 + (p.vertical.delay_s, 0.0)


def channel_discretization(p: VehicleParams, channel: int, mass_ratio: float = 1.0) -> Discretized:
    """Discrete matrices of one channel of one vehicle. Column 0 of ``ge`` is the exogenous
    input (wind), column 1 the constant drift (gravity, vertical channel only)."""
    if channel in (Ch.TILT_N, Ch.TILT_E):
        a, b, e = tilt_matrices(p)
    elif channel in (Ch.LAT_N, Ch.LAT_E):
        a, b, e = lateral_matrices(p, mass_ratio)
    elif channel == Ch.VERT:
        a, b, e = vertical_matrices(p, mass_ratio)
    else:
        a, b, e = yaw_matrices(p)
    drift = np.zeros(SLOTS)
    if channel == Ch.VERT:
        drift[Vertical.VEL] = -GRAVITY
    return discretize(a, b, np.stack([e, drift], axis=-1), delays(p)[channel], p.dt)


class Plant:
    """The six channels of a batch of vehicles.

    Args:
        params: model parameters (``params.dt`` is the step).
        batch: leading shape, e.g. ``(environments, vehicles)``.

    Attributes:
        state: (*batch, 3, 6): ``state[..., slot, channel]``.
        wind: (*batch, 6) air speed along each channel (lateral N/E, vertical up; others 0).
        mass_ratio: (*batch,) m / m0.
    """

    def __init__(self, params: VehicleParams, batch: tuple[int, ...]) -> None:
        self.params = params
        self.batch = batch
        self.state = np.zeros(batch + (SLOTS, Ch.COUNT))
        self.wind = np.zeros(batch + (Ch.COUNT,))
        self.wind_on = False
        self.delay = DelayLine(batch, [DelaySplit.of(t, params.dt).steps for t in delays(params)])
        self.set_mass_ratio(np.ones(batch))

    def set_mass_ratio(self, mass_ratio: FloatArray) -> None:
        """Change m / m0 per vehicle (*batch); the states carry over, only the physics changes."""
        self.mass_ratio = np.broadcast_to(np.asarray(mass_ratio, dtype=np.float64), self.batch).copy()
        unique, inverse = np.unique(self.mass_ratio, return_inverse=True)
        stacks = [self._stack(float(r)) for r in unique]
        if len(stacks) == 1:
            self.phi, g0, g1, ge, drift = stacks[0]
        else:
            idx = inverse.reshape(self.batch)
            self.phi, g0, g1, ge, drift = (np.stack(part)[idx] for part in zip(*stacks))
        # As (…, slot, channel) arrays: phi @ x becomes three elementwise products over rows of
        # six channels. No BLAS: its kernels (and sums) differ with the batch size and the CPU,
        # and a batch of one must agree with a batch of many bit for bit.
        self._phi_columns = tuple(np.ascontiguousarray(np.swapaxes(self.phi[..., j], -1, -2)) for j in range(SLOTS))
        self.g0, self.g1, self.ge, self.drift = (np.ascontiguousarray(np.swapaxes(m, -1, -2))
                                                 for m in (g0, g1, ge, drift))

    def _stack(self, mass_ratio: float) -> tuple[FloatArray, ...]:
        """(phi (6,3,3), g0 (6,3), g1 (6,3), ge (6,3), drift (6,3)) at one mass, channel first."""
        discs = [channel_discretization(self.params, k, mass_ratio) for k in range(Ch.COUNT)]
        return (np.stack([d.phi for d in discs]), np.stack([d.g0 for d in discs]),
                np.stack([d.g1 for d in discs]), np.stack([d.ge[:, 0] for d in discs]),
                np.stack([d.ge[:, 1] for d in discs]))

    def set_wind(self, wind_ned: FloatArray) -> None:
        """Air velocity (*batch, 3) in NED, held until changed."""
        self.wind_on = True
        self.wind[..., Ch.LAT] = wind_ned[..., :2]
        self.wind[..., Ch.VERT] = -wind_ned[..., 2]

    def fill_inputs(self, channel: int, value: FloatArray | float, mask: FloatArray | None = None) -> None:
        """Set a channel's whole input history (e.g. hover thrust at a reset)."""
        self.delay.fill(channel, value, mask)

    def step(self, u: FloatArray) -> None:
        """Advance one step with the inputs ``u`` (*batch, 6) held over it."""
        tap0, tap1 = self.delay.push(u)
        s, (c0, c1, c2) = self.state, self._phi_columns
        x = c0 * s[..., 0:1, :]
        x += c1 * s[..., 1:2, :]
        x += c2 * s[..., 2:3, :]
        x += self.g0 * tap0[..., None, :]
        x += self.g1 * tap1[..., None, :]
        x += self.drift
        if self.wind_on:
            x += self.ge * self.wind[..., None, :]
        self.state = x
