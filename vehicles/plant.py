"""The open-loop plant: four groups of exactly discretized, delayed linear channels.

Every array is batched: ``batch`` is the leading shape ``(environments, vehicles)`` (or any
shape), then the channel axis, then the state axis. The groups and their named state slots:

============  ========  ======================================  ===========================
group         channels  state (per channel)                     delayed input
============  ========  ======================================  ===========================
``tilt``      N, E      ``F`` propulsion, ``RATE``, ``ANGLE``     attitude command
``lateral``   N, E      ``VEL``, ``POS``                          tilt angle (rad)
``vertical``  up        ``F`` thrust, ``VEL`` climb, ``ALT``      thrust command
``yaw``       -         ``RATE``, ``ANGLE``                       yaw-rate reference
============  ========  ======================================  ===========================

Tilt N is the tilt that accelerates the vehicle north (a nose-down pitch when it faces north);
the geometric attitude controller of the paper makes each of these axes its own linear channel.
The lateral and vertical groups depend on the mass (drag time constant and thrust-to-acceleration
gain), so their matrices are per vehicle; tilt and yaw matrices are shared.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vehicles.lti import DelayLine, Discretized, FloatArray, discretize
from vehicles.params import GRAVITY, VehicleParams

NORTH, EAST = 0, 1
"""Channel indices of the tilt and lateral groups."""


class Tilt:
    F, RATE, ANGLE = 0, 1, 2
    SIZE = 3


class Lateral:
    VEL, POS = 0, 1
    SIZE = 2
    EXO_WIND = 0


class Vertical:
    F, VEL, ALT = 0, 1, 2
    SIZE = 3
    EXO_GRAVITY, EXO_WIND = 0, 1


class Yaw:
    RATE, ANGLE = 0, 1
    SIZE = 2


@dataclass
class ChannelGroup:
    """A batch of delayed LTI channels sharing one structure.

    Attributes:
        disc: discrete matrices; either shared (``phi`` (n, n)) or per vehicle (``phi``
            (*batch, 1, n, n), the 1 broadcasting over channels).
        state: (*batch, channels, n).
        delay: ring buffer of the delayed input, (*batch, channels) per entry.
    """

    disc: Discretized
    state: FloatArray
    delay: DelayLine

    @classmethod
    def create(cls, disc: Discretized, batch: tuple[int, ...], channels: int) -> ChannelGroup:
        n = disc.phi.shape[-1]
        return cls(
            disc=disc,
            state=np.zeros(batch + (channels, n)),
            delay=DelayLine(batch + (channels,), disc.delay.steps),
        )

    def step(self, u: FloatArray, exo: FloatArray | None = None) -> None:
        """Advance one step with delayed input ``u`` (*batch, channels) and exogenous ``exo``
        (*batch, channels, n_exo) held over the step."""
        tap0, tap1 = self.delay.push(u)
        d = self.disc
        x = np.matmul(d.phi, self.state[..., None])[..., 0]
        x += d.g0 * tap0[..., None] + d.g1 * tap1[..., None]
        if exo is not None:
            x += np.matmul(d.ge, exo[..., None])[..., 0]
        self.state = x


def tilt_matrices(p: VehicleParams) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Continuous (A, b, E) of one tilt axis."""
    att = p.attitude
    a = np.zeros((3, 3))
    a[Tilt.F, Tilt.F] = -1.0 / att.propulsion_tc_s
    a[Tilt.RATE, Tilt.F] = att.gain / att.drag_tc_s
    a[Tilt.RATE, Tilt.RATE] = -1.0 / att.drag_tc_s
    a[Tilt.ANGLE, Tilt.RATE] = 1.0
    b = np.zeros(3)
    b[Tilt.F] = 1.0 / att.propulsion_tc_s
    return a, b, np.zeros((3, 1))


def lateral_matrices(p: VehicleParams, mass_ratio: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Continuous (A, b, E) of one lateral axis per vehicle; ``mass_ratio`` (*batch) = m / m0.

    ``v' = (K theta - (v - w)) / T`` with ``T = T0 m/m0`` and ``K = K0 m/m0``: the acceleration
    per radian of tilt ``K/T`` does not depend on the mass, the drag deceleration does.
    """
    lat = p.lateral
    t = lat.drag_tc_s * mass_ratio
    k = lat.gain * mass_ratio
    shape = mass_ratio.shape
    a = np.zeros(shape + (2, 2))
    a[..., Lateral.VEL, Lateral.VEL] = -1.0 / t
    a[..., Lateral.POS, Lateral.VEL] = 1.0
    b = np.zeros(shape + (2,))
    b[..., Lateral.VEL] = k / t
    e = np.zeros(shape + (2, 1))
    e[..., Lateral.VEL, Lateral.EXO_WIND] = 1.0 / t
    return a, b, e


def vertical_matrices(p: VehicleParams, mass_ratio: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Continuous (A, b, E) of the vertical axis per vehicle.

    ``f' = (u - f) / T_prop``; ``v' = g f / (m/m0) - g - (v - w) / T``: the same thrust lifts
    a heavier vehicle less, and the drag time constant grows with the mass.
    """
    vert = p.vertical
    t = vert.drag_tc_s * mass_ratio
    shape = mass_ratio.shape
    a = np.zeros(shape + (3, 3))
    a[..., Vertical.F, Vertical.F] = -1.0 / vert.propulsion_tc_s
    a[..., Vertical.VEL, Vertical.F] = GRAVITY / mass_ratio
    a[..., Vertical.VEL, Vertical.VEL] = -1.0 / t
    a[..., Vertical.ALT, Vertical.VEL] = 1.0
    b = np.zeros(shape + (3,))
    b[..., Vertical.F] = 1.0 / vert.propulsion_tc_s
    e = np.zeros(shape + (3, 2))
    e[..., Vertical.VEL, Vertical.EXO_GRAVITY] = -GRAVITY
    e[..., Vertical.VEL, Vertical.EXO_WIND] = 1.0 / t
    return a, b, e


def yaw_matrices(p: VehicleParams) -> tuple[FloatArray, FloatArray, FloatArray]:
    a = np.array([[-1.0 / p.yaw.rate_tc_s, 0.0], [1.0, 0.0]])
    b = np.array([1.0 / p.yaw.rate_tc_s, 0.0])
    return a, b, np.zeros((2, 1))


def discretize_per_vehicle(
    matrices: tuple[FloatArray, FloatArray, FloatArray], mass_ratio: FloatArray, tau: float, h: float
) -> Discretized:
    """Discretize mass-dependent matrices once per distinct mass, then gather per vehicle.

    Returns matrices shaped (*batch, 1, ...) so they broadcast over the channel axis.
    """
    a, b, e = matrices
    _, first, inverse = np.unique(mass_ratio.ravel(), return_index=True, return_inverse=True)
    flat = (a.reshape((-1,) + a.shape[-2:])[first], b.reshape((-1, b.shape[-1]))[first],
            e.reshape((-1,) + e.shape[-2:])[first])
    d = discretize(*flat, tau=tau, h=h)
    shape = mass_ratio.shape
    idx = inverse.reshape(shape)

    def gather(m: FloatArray) -> FloatArray:
        return m[idx][..., None, :] if m.ndim == 2 else m[idx][..., None, :, :]

    return Discretized(phi=gather(d.phi), g0=gather(d.g0), g1=gather(d.g1), ge=gather(d.ge), delay=d.delay)


class Plant:
    """The four channel groups of a batch of vehicles.

    Args:
        params: model parameters (``params.dt`` is the step).
        batch: leading shape, e.g. ``(environments, vehicles)``.
    """

    def __init__(self, params: VehicleParams, batch: tuple[int, ...]) -> None:
        self.params = params
        self.batch = batch
        h = params.dt
        self.tilt = ChannelGroup.create(discretize(*tilt_matrices(params), params.attitude.delay_s, h), batch, 2)
        self.yaw = ChannelGroup.create(discretize(*yaw_matrices(params), 0.0, h), batch, 1)
        self.mass_ratio = np.ones(batch)
        self.lateral = ChannelGroup.create(self._lateral_disc(), batch, 2)
        self.vertical = ChannelGroup.create(self._vertical_disc(), batch, 1)
        self.vertical_exo = np.zeros(batch + (1, 2))
        self.vertical_exo[..., Vertical.EXO_GRAVITY] = 1.0
        self.lateral_exo = np.zeros(batch + (2, 1))

    def _lateral_disc(self) -> Discretized:
        p = self.params
        return discretize_per_vehicle(lateral_matrices(p, self.mass_ratio), self.mass_ratio, p.lateral.delay_s, p.dt)

    def _vertical_disc(self) -> Discretized:
        p = self.params
        return discretize_per_vehicle(vertical_matrices(p, self.mass_ratio), self.mass_ratio, p.vertical.delay_s, p.dt)

    def set_mass_ratio(self, mass_ratio: FloatArray) -> None:
        """Change m / m0 per vehicle (*batch); the states carry over, only the physics changes."""
        self.mass_ratio = np.broadcast_to(np.asarray(mass_ratio, dtype=np.float64), self.batch).copy()
        self.lateral.disc = self._lateral_disc()
        self.vertical.disc = self._vertical_disc()

    def set_wind(self, wind_ned: FloatArray) -> None:
        """Air velocity (*batch, 3) in NED, held until changed."""
        self.lateral_exo[..., Lateral.EXO_WIND] = wind_ned[..., :2]
        self.vertical_exo[..., 0, Vertical.EXO_WIND] = -wind_ned[..., 2]

    def step(self, attitude_cmd: FloatArray, thrust_cmd: FloatArray, yaw_rate_ref: FloatArray) -> None:
        """Advance one step.

        Args:
            attitude_cmd: (*batch, 2) attitude commands of the N and E tilt axes.
            thrust_cmd: (*batch,) thrust / nominal hover thrust.
            yaw_rate_ref: (*batch,) rad/s.
        """
        tilt_now = self.tilt.state[..., Tilt.ANGLE]
        self.lateral.step(tilt_now, self.lateral_exo)
        self.tilt.step(attitude_cmd)
        self.vertical.step(thrust_cmd[..., None], self.vertical_exo)
        self.yaw.step(yaw_rate_ref[..., None])
