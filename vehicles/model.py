"""The closed-loop multirotor: velocity reference in, motion out; batched over any leading shape.

One implementation for everything that flies: the vehicle process uses a batch of ``(1, 1)``,
the training environment ``(environments, vehicles)``. Per internal step ``params.dt``:

1. horizontal velocity PI (conditional integration, tilt-norm limit) -> tilt references;
2. attitude PD (derivative on the measured rate) -> attitude commands;
3. vertical velocity PI around the nominal hover thrust -> thrust command;
4. heading P (or a yaw-rate reference) -> yaw-rate reference;
5. the exactly discretized plant (``vehicles.plant``), then ground contact.

The payload's physics: a payload of ``p`` kg makes the mass ``m = m0 + p``. It is carried at the
centre of gravity, so the attitude plant does not change. Mass-dependent: the lateral and vertical
drag time constants ``T = T0 m/m0`` (same drag, more inertia), the lateral gain ``K = K0 m/m0``
(same acceleration per radian of tilt), and the vertical acceleration per unit thrust,
``g m0/m``. The controller gains do not change (an autopilot is not retuned in flight): after a
drop the vehicle has surplus thrust and climbs until the vertical integrator unwinds.
"""

from __future__ import annotations

import numpy as np

from vehicles.lti import FloatArray
from vehicles.params import VehicleParams
from vehicles.plant import EAST, NORTH, Lateral, Plant, Tilt, Vertical, Yaw


def wrap_angle(angle: FloatArray) -> FloatArray:
    """Wrap radians to [-pi, pi)."""
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


class Multirotor:
    """A batch of identified multirotors under their low-level controllers.

    Args:
        params: model, gains and limits; ``params.dt`` is the internal step.
        batch: leading shape of every array, e.g. ``(environments, vehicles)``.

    Every vehicle starts on the ground at the origin, motors off.
    """

    def __init__(self, params: VehicleParams | None = None, batch: tuple[int, ...] = (1, 1)) -> None:
        self.params = params if params is not None else VehicleParams()
        self.batch = tuple(batch)
        self.plant = Plant(self.params, self.batch)
        self.velocity_integral = np.zeros(self.batch + (2,))
        self.climb_integral = np.zeros(self.batch)
        self.motors_on = np.zeros(self.batch, dtype=bool)
        self.payload_kg = np.zeros(self.batch)
        self.acceleration_ned = np.zeros(self.batch + (3,))
        d = self.params.disturbances
        self._rng = np.random.default_rng(d.seed)
        self._gust = np.zeros(self.batch + (3,))

    # ----------------------------------------------------------------- configuration
    def set_payload(self, payload_kg: FloatArray | float) -> None:
        """Set the payload mass (kg, broadcast to the batch); takes effect at the next step."""
        payload = np.broadcast_to(np.asarray(payload_kg, dtype=np.float64), self.batch)
        if not np.all(np.isfinite(payload)) or np.any(payload < 0):
            raise ValueError("payload must be finite and >= 0")
        self.payload_kg = payload.copy()
        self.plant.set_mass_ratio((self.params.mass_kg + self.payload_kg) / self.params.mass_kg)

    def reset(
        self,
        mask: FloatArray | None = None,
        position_ned: FloatArray | None = None,
        yaw: FloatArray | None = None,
        airborne: bool = False,
    ) -> None:
        """Put vehicles (all, or where ``mask`` (*batch) is true) at rest.

        Args:
            position_ned: (*batch, 3) start positions; default the origin.
            yaw: (*batch,) start headings, rad.
            airborne: hovering in trim (motors on, thrust = weight) instead of on the ground.
        """
        m = np.ones(self.batch, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        pos = np.zeros(self.batch + (3,)) if position_ned is None else np.asarray(position_ned, dtype=np.float64)
        hdg = np.zeros(self.batch) if yaw is None else np.asarray(yaw, dtype=np.float64)
        p = self.plant
        for group in (p.tilt, p.lateral, p.vertical, p.yaw):
            group.state[m] = 0.0
        p.lateral.state[m, :, Lateral.POS] = pos[m][:, :2]
        p.vertical.state[m, 0, Vertical.ALT] = -pos[m][:, 2]
        p.yaw.state[m, 0, Yaw.ANGLE] = hdg[m]
        trim = p.mass_ratio if airborne else np.zeros(self.batch)
        p.vertical.state[m, 0, Vertical.F] = trim[m]
        p.tilt.delay.fill(0.0, m)
        p.lateral.delay.fill(0.0, m)
        p.yaw.delay.fill(0.0, m)
        p.vertical.delay.fill(trim[m][:, None], m)
        self.velocity_integral[m] = 0.0
        self.climb_integral[m] = (trim[m] - 1.0) if airborne else 0.0
        self.motors_on[m] = airborne
        self.acceleration_ned[m] = 0.0

    # ----------------------------------------------------------------- stepping
    def clip_reference(self, velocity_ref: FloatArray) -> FloatArray:
        """Apply the speed and climb/descent limits to (*batch, 3) NED velocity references."""
        lim = self.params.limits
        v = np.array(velocity_ref, dtype=np.float64)
        speed = np.hypot(v[..., NORTH], v[..., EAST])
        scale = np.minimum(1.0, lim.max_speed / np.maximum(speed, 1e-12))
        v[..., :2] *= scale[..., None]
        v[..., 2] = np.clip(v[..., 2], -lim.max_climb, lim.max_descent)
        return v

    def step(
        self,
        velocity_ref: FloatArray,
        yaw_rate_ref: FloatArray | None = None,
        yaw_ref: FloatArray | None = None,
        steps: int = 1,
    ) -> None:
        """Advance ``steps`` internal steps holding the references.

        Args:
            velocity_ref: (*batch, 3) NED velocity reference, m/s (limits applied here).
            yaw_rate_ref: (*batch,) rad/s; used where ``yaw_ref`` is None or NaN.
            yaw_ref: (*batch,) heading reference, rad, NaN for "use the rate".
        """
        v_ref = self.clip_reference(velocity_ref)
        rate = np.zeros(self.batch) if yaw_rate_ref is None else np.asarray(yaw_rate_ref, dtype=np.float64)
        max_rate = self.params.yaw.max_rate
        rate = np.clip(rate, -max_rate, max_rate)
        for _ in range(steps):
            yaw_rate = rate if yaw_ref is None else self._yaw_rate_toward(yaw_ref, rate)
            self._step_once(v_ref, yaw_rate)

    def _yaw_rate_toward(self, yaw_ref: FloatArray, fallback_rate: FloatArray) -> FloatArray:
        y = self.params.yaw
        err = wrap_angle(yaw_ref - self.plant.yaw.state[..., 0, Yaw.ANGLE])
        toward = np.clip(y.angle_gain * err, -y.max_rate, y.max_rate)
        return np.where(np.isnan(yaw_ref), fallback_rate, toward)

    def _step_once(self, v_ref: FloatArray, yaw_rate_ref: FloatArray) -> None:
        p, g, h = self.plant, self.params.gains, self.params.dt
        if self._gust_on:
            self._update_wind()
        tilt_ref = self._velocity_loop(v_ref[..., :2], g, h)
        tilt = p.tilt.state
        attitude_cmd = g.tilt_kp * (tilt_ref - tilt[..., Tilt.ANGLE]) - g.tilt_kd * tilt[..., Tilt.RATE]
        thrust_cmd = self._climb_loop(-v_ref[..., 2], g, h)
        off = ~self.motors_on
        attitude_cmd[off] = 0.0
        thrust_cmd[off] = 0.0
        velocity_before = self.velocity_ned
        resting = p.vertical.state[..., 0, Vertical.ALT] <= 0.0
        held = p.lateral.state[resting][..., Lateral.POS] if resting.any() else None
        p.step(attitude_cmd, thrust_cmd, yaw_rate_ref)
        self._ground_contact(resting, held)
        self.acceleration_ned = (self.velocity_ned - velocity_before) / h

    def _velocity_loop(self, v_ref_h: FloatArray, g, h: float) -> FloatArray:
        """Horizontal velocity PI with a tilt-norm limit; integrates only while unsaturated."""
        err = v_ref_h - self.plant.lateral.state[..., Lateral.VEL]
        raw = g.velocity_kp * err + self.velocity_integral
        norm = np.hypot(raw[..., NORTH], raw[..., EAST])
        scale = np.minimum(1.0, self.params.limits.max_tilt / np.maximum(norm, 1e-12))
        free = (scale >= 1.0) & self.motors_on
        self.velocity_integral += (g.velocity_kp / g.velocity_ti_s * h) * err * free[..., None]
        return raw * scale[..., None]

    def _climb_loop(self, climb_ref: FloatArray, g, h: float) -> FloatArray:
        """Vertical velocity PI around the nominal hover thrust, clipped to [0, max_thrust]."""
        err = climb_ref - self.plant.vertical.state[..., 0, Vertical.VEL]
        raw = 1.0 + g.climb_kp * err + self.climb_integral
        cmd = np.clip(raw, 0.0, self.params.vertical.max_thrust)
        free = ((raw == cmd) | ((raw > cmd) == (err < 0))) & self.motors_on
        self.climb_integral += (g.climb_kp / g.climb_ti_s * h) * err * free
        return cmd

    def _ground_contact(self, resting: FloatArray, held: FloatArray | None) -> None:
        """The ground holds the vehicle: no sinking, and no sliding or tilting while it rests.

        Args:
            resting: (*batch,) bool, on the ground before this step.
            held: (n_resting, 2) their horizontal positions before this step.
        """
        vert = self.plant.vertical.state
        grounded = vert[..., 0, Vertical.ALT] <= 0.0
        if not grounded.any():
            return
        vert[grounded, 0, Vertical.ALT] = 0.0
        vert[grounded, 0, Vertical.VEL] = np.maximum(vert[grounded, 0, Vertical.VEL], 0.0)
        lat = self.plant.lateral.state
        if held is not None:
            still = grounded[resting]
            lat[resting, :, Lateral.POS] = np.where(still[:, None], held, lat[resting, :, Lateral.POS])
        lat[grounded, :, Lateral.VEL] = 0.0
        self.plant.tilt.state[grounded] = 0.0
        self.velocity_integral[grounded] = 0.0

    # ----------------------------------------------------------------- disturbances
    @property
    def _gust_on(self) -> bool:
        return self.params.disturbances.wind_enabled

    def _update_wind(self) -> None:
        d, h = self.params.disturbances, self.params.dt
        if d.gust_std > 0:
            decay = np.exp(-h / d.gust_tc_s)
            kick = d.gust_std * np.sqrt(1.0 - decay * decay)
            self._gust = decay * self._gust + kick * self._rng.standard_normal(self._gust.shape)
        self.plant.set_wind(np.asarray(d.wind_ned) + self._gust)

    # ----------------------------------------------------------------- outputs
    @property
    def position_ned(self) -> FloatArray:
        """(*batch, 3) m."""
        p = self.plant
        out = np.empty(self.batch + (3,))
        out[..., :2] = p.lateral.state[..., Lateral.POS]
        out[..., 2] = -p.vertical.state[..., 0, Vertical.ALT]
        return out

    @property
    def velocity_ned(self) -> FloatArray:
        """(*batch, 3) m/s."""
        p = self.plant
        out = np.empty(self.batch + (3,))
        out[..., :2] = p.lateral.state[..., Lateral.VEL]
        out[..., 2] = -p.vertical.state[..., 0, Vertical.VEL]
        return out

    @property
    def yaw(self) -> FloatArray:
        """(*batch,) heading, rad, wrapped to [-pi, pi)."""
        return wrap_angle(self.plant.yaw.state[..., 0, Yaw.ANGLE])

    @property
    def attitude(self) -> FloatArray:
        """(*batch, 3) roll, pitch, yaw in rad: the N/E tilts seen from the body's heading."""
        return self._to_body(self.plant.tilt.state[..., Tilt.ANGLE], self.yaw)

    @property
    def body_rates(self) -> FloatArray:
        """(*batch, 3) roll, pitch, yaw rates, rad/s."""
        p = self.plant
        return self._to_body(p.tilt.state[..., Tilt.RATE], p.yaw.state[..., 0, Yaw.RATE])

    def _to_body(self, tilt_ne: FloatArray, third: FloatArray) -> FloatArray:
        yaw = self.yaw
        c, s = np.cos(yaw), np.sin(yaw)
        out = np.empty(self.batch + (3,))
        out[..., 0] = -s * tilt_ne[..., NORTH] + c * tilt_ne[..., EAST]
        out[..., 1] = -(c * tilt_ne[..., NORTH] + s * tilt_ne[..., EAST])
        out[..., 2] = third
        return out

    @property
    def thrust(self) -> FloatArray:
        """(*batch,) thrust / nominal hover thrust."""
        return self.plant.vertical.state[..., 0, Vertical.F].copy()

    @property
    def on_ground(self) -> FloatArray:
        """(*batch,) bool: resting on the ground."""
        vert = self.plant.vertical.state[..., 0, :]
        return (vert[..., Vertical.ALT] <= 0.0) & (vert[..., Vertical.VEL] <= 0.0)

    def measured(self) -> dict[str, FloatArray]:
        """Position, velocity and attitude as sensors report them (with the configured noise)."""
        d = self.params.disturbances
        out = {"position_ned": self.position_ned, "velocity_ned": self.velocity_ned, "attitude": self.attitude}
        if d.noise_enabled:
            for key, std in (("position_ned", d.position_noise_std), ("velocity_ned", d.velocity_noise_std),
                             ("attitude", d.attitude_noise_std)):
                out[key] = out[key] + std * self._rng.standard_normal(out[key].shape)
        return out
