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
are independent here: ``vehicles.dynamics.model`` closes the loops and feeds each tilt angle to its
lateral channel. Lateral and vertical matrices depend on the mass (drag time constant,
thrust-to-acceleration gain): the plant keeps one set per distinct mass and each vehicle's
index into them. The stepping itself is compiled (``vehicles.dynamics.kernel``).
"""

from __future__ import annotations

import numpy as np

from vehicles.dynamics import kernel
from vehicles.dynamics.channels import SLOTS, Ch, Lateral, Tilt, Vertical, Yaw
from vehicles.dynamics.lti import DelayLine, DelaySplit, Discretized, FloatArray, discretize
from vehicles.dynamics.model_params import GRAVITY, VehicleParams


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
        # One set of matrices per distinct mass; each vehicle indexes its own.
        stacks = [self._stack(float(r)) for r in unique]
        self._matrices = [np.ascontiguousarray(np.stack(part)) for part in zip(*stacks)]
        self._mass_class = np.ascontiguousarray(inverse.reshape(-1), dtype=np.int64)
        self._arrays: kernel.PlantArrays | None = None

    def _stack(self, mass_ratio: float) -> tuple[FloatArray, ...]:
        """The kernel's matrices at one mass: phi (3 from-slot, 3 to-slot, 6 channels), then g0,
        g1, ge (wind) and drift (gravity), each (3 slots, 6 channels)."""
        discs = [channel_discretization(self.params, k, mass_ratio) for k in range(Ch.COUNT)]
        phi = np.stack([d.phi for d in discs], axis=-1)  # (to, from, channel)
        return (
            np.swapaxes(phi, 0, 1),
            np.stack([d.g0 for d in discs], axis=-1),
            np.stack([d.g1 for d in discs], axis=-1),
            np.stack([d.ge[:, 0] for d in discs], axis=-1),
            np.stack([d.ge[:, 1] for d in discs], axis=-1),
        )

    def arrays(self) -> kernel.PlantArrays:
        """Flat views for ``vehicles.dynamics.kernel`` (V = prod(batch) vehicles), made once per mass: the
        state and the delay line are only ever written in place, never replaced."""
        if self._arrays is None:
            self._arrays = self._flat_views()
        return self._arrays

    def _flat_views(self) -> kernel.PlantArrays:
        phi, g0, g1, ge, drift = self._matrices
        tap0, tap1 = self.delay.tap_tables
        return kernel.PlantArrays(
            np.reshape(self.state, (-1, SLOTS, Ch.COUNT), copy=False),
            phi,
            g0,
            g1,
            ge,
            drift,
            self._mass_class,
            np.reshape(self.delay.buffer, (-1, Ch.COUNT, self.delay.length), copy=False),
            tap0,
            tap1,
        )

    def wind_rows(self) -> FloatArray:
        """(1, V, 6) the held wind for the kernel, or (0, V, 6) without wind."""
        flat = self.wind.reshape(1, -1, Ch.COUNT)
        return flat if self.wind_on else flat[:0]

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
        u = np.ascontiguousarray(np.broadcast_to(u, self.batch + (Ch.COUNT,)), dtype=np.float64)
        kernel.open_loop(self.arrays(), u.reshape(-1, Ch.COUNT), self.wind_rows(), int(self.delay.advance(1)[0]))
