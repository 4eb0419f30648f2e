"""The closed-loop multirotor: velocity reference in, motion out; batched over any leading shape.

One implementation for everything that flies: the vehicle process uses a batch of ``(1, 1)``,
the training environment ``(environments, vehicles)``. Per internal step ``params.dt``:

1. horizontal velocity PI (conditional integration, tilt-norm limit) -> tilt references;
2. attitude PD (derivative on the measured rate) -> attitude commands;
3. vertical velocity PI around the nominal hover thrust -> thrust command;
4. heading P (or a yaw-rate reference) -> yaw-rate reference;
5. the exactly discretized plant (``vehicles.dynamics.plant``), then ground contact.

The payload's physics: a payload of ``p`` kg makes the mass ``m = m0 + p``. It is carried at the
centre of gravity, so the attitude plant does not change. Mass-dependent: the lateral and vertical
drag time constants ``T = T0 m/m0`` (same drag, more inertia), the lateral gain ``K = K0 m/m0``
(same acceleration per radian of tilt), and the vertical acceleration per unit thrust,
``g m0/m``. The controller gains do not change (an autopilot is not retuned in flight): after a
drop the vehicle has surplus thrust and climbs until the vertical integrator unwinds.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from contracts import portable
from vehicles.dynamics import kernel
from vehicles.dynamics.lti import FloatArray
from vehicles.dynamics.model_params import VehicleParams
from vehicles.dynamics.plant import Ch, Lateral, Plant, Tilt, Vertical, Yaw

NORTH, EAST = 0, 1
"""Indices of the horizontal axes in (*batch, 2) arrays."""


def warm_up() -> None:
    """Compile the internal steps as a vehicle process runs them, or load them from numba's
    cache: a harness calls this once before it starts many vehicle processes, which then all
    find the compiled steps instead of compiling them at once (a few CPU-seconds each). The
    attitude's ufuncs too: numba builds a ufunc's wrapper in every process (about 0.1 s of CPU),
    which is then done before the first tick, not in it."""
    model = Multirotor()
    model.step(np.zeros((1, 1, 3)), np.zeros((1, 1)), np.full((1, 1), np.nan))
    _ = model.attitude


def wrap_angle(angle: FloatArray) -> FloatArray:
    """Wrap radians to [-pi, pi)."""
    return (angle + portable.PI) % (2.0 * portable.PI) - portable.PI


class Multirotor:
    """A batch of identified multirotors under their low-level controllers.

    Args:
        params: model, gains and limits; ``params.dt`` is the internal step.
        batch: leading shape of every array, e.g. ``(environments, vehicles)``.
        seeds: each vehicle's seed of its gusts and sensor noise, in flat batch order (default:
            ``params.disturbances.seed + v``); one generator per vehicle, so a vehicle draws the
            same in any batch.

    Every vehicle starts on the ground at the origin, motors off.
    """

    def __init__(
        self, params: VehicleParams | None = None, batch: tuple[int, ...] = (1, 1), seeds: tuple[int, ...] | None = None
    ) -> None:
        self.params = params if params is not None else VehicleParams()
        self.batch = tuple(batch)
        self.plant = Plant(self.params, self.batch)
        self.velocity_integral = np.zeros(self.batch + (2,))
        self.climb_integral = np.zeros(self.batch)
        self.motors_on = np.zeros(self.batch, dtype=bool)
        self.payload_kg = np.zeros(self.batch)
        d = self.params.disturbances
        count = int(np.prod(self.batch))
        seeds = tuple(d.seed + v for v in range(count)) if seeds is None else seeds
        if len(seeds) != count:
            raise ValueError(f"{len(seeds)} seeds for {count} vehicles")
        self._rngs = [np.random.default_rng(s) for s in seeds] if d.wind_enabled or d.noise_enabled else []
        """One generator per vehicle (flat batch index), so that a vehicle's wind and noise do not
        depend on which other vehicles share its batch."""
        self._gust = np.zeros(self.batch + (3,))
        self._wind_on = d.wind_enabled
        self._grounded = np.ones(self.batch, dtype=bool)
        self._lateral_velocity_before = np.zeros(self.batch + (2,))
        self._climb_before = np.zeros(self.batch)
        self._loop = self._flat_loop_arrays()
        """The kernel's views of the controller arrays above (only ever written in place)."""
        self._constants_of: tuple[VehicleParams, kernel.Constants] | None = None
        """The kernel's constants and the parameters they were derived from."""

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
        p.state[m] = 0.0
        p.state[m, Lateral.POS, Ch.LAT_N] = pos[m][:, 0]
        p.state[m, Lateral.POS, Ch.LAT_E] = pos[m][:, 1]
        p.state[m, Vertical.ALT, Ch.VERT] = -pos[m][:, 2]
        p.state[m, Yaw.ANGLE, Ch.YAW] = hdg[m]
        trim = p.mass_ratio if airborne else np.zeros(self.batch)
        p.state[m, Vertical.F, Ch.VERT] = trim[m]
        for channel in range(Ch.COUNT):
            p.fill_inputs(channel, trim[m] if channel == Ch.VERT else 0.0, m)
        self.velocity_integral[m] = 0.0
        self.climb_integral[m] = (trim[m] - 1.0) if airborne else 0.0
        self.motors_on[m] = airborne
        self._grounded[...] = p.state[..., Vertical.ALT, Ch.VERT] <= 0.0
        self._lateral_velocity_before[m] = 0.0
        self._climb_before[m] = 0.0

    def with_step(self, dt: float, inputs: FloatArray) -> Multirotor:
        """The same vehicles stepping by ``dt`` from now on: the state, payload, gusts and the
        wind's and noise's generators carry over; the new delay lines hold ``inputs`` (*batch, 6),
        as if they had been held (the inputs in flight are not resampled)."""
        new = Multirotor(replace(self.params, dt=dt), self.batch)
        new.set_payload(self.payload_kg)
        new.plant.state[...] = self.plant.state
        new.velocity_integral[...], new.climb_integral[...] = self.velocity_integral, self.climb_integral
        new.motors_on[...], new._grounded[...] = self.motors_on, self._grounded
        new._rngs, new._gust = self._rngs, self._gust
        held = np.broadcast_to(inputs, self.batch + (Ch.COUNT,))
        for channel in range(Ch.COUNT):
            new.plant.fill_inputs(channel, held[..., channel])
        return new

    # ----------------------------------------------------------------- stepping
    def clip_reference(self, velocity_ref: FloatArray) -> FloatArray:
        """Apply the speed and climb/descent limits to (*batch, 3) NED velocity references."""
        lim = self.params.limits
        v = np.array(velocity_ref, dtype=np.float64)
        speed = portable.ufunc("hypot")(v[..., NORTH], v[..., EAST])
        if speed.max() > lim.max_speed:
            v[..., :2] *= np.minimum(1.0, lim.max_speed / np.maximum(speed, 1e-12))[..., None]
        v[..., 2] = np.minimum(np.maximum(v[..., 2], -lim.max_climb), lim.max_descent)
        return v

    def step(
        self,
        velocity_ref: FloatArray,
        yaw_rate_ref: FloatArray | None = None,
        yaw_ref: FloatArray | None = None,
        steps: int = 1,
    ) -> None:
        """Advance ``steps`` internal steps holding the references (``vehicles.dynamics.kernel``).

        Args:
            velocity_ref: (*batch, 3) NED velocity reference, m/s (limits applied here).
            yaw_rate_ref: (*batch,) rad/s; used where ``yaw_ref`` is None or NaN.
            yaw_ref: (*batch,) heading reference, rad, NaN for "use the rate".
        """
        if steps < 1:
            return
        v_ref = self.clip_reference(velocity_ref)
        max_rate = self.params.yaw.max_rate
        rate = (
            np.zeros(self.batch)
            if yaw_rate_ref is None
            else np.minimum(np.maximum(np.asarray(yaw_rate_ref, dtype=np.float64), -max_rate), max_rate)
        )
        target, use_rate = self._heading_target(yaw_ref)
        ref = kernel.References(
            v_ref.reshape(-1, 3),
            self._batched(rate).reshape(-1),
            target.reshape(-1),
            use_rate.reshape(-1),
        )
        wind = self._wind_rows(steps) if self._wind_on else self.plant.wind_rows()
        kernel.closed_loop(
            self.plant.arrays(), self._loop, ref, self._constants(), wind, self.plant.delay.advance(steps)
        )

    def step_open_loop(self, commands: FloatArray) -> None:
        """Advance one internal step under another controller's commands, not this model's own:
        the plant's inputs ``commands`` (*batch, 6) in ``Ch`` order (attitude commands N/E,
        tilt angles for the lateral channels, thrust / nominal hover, yaw-rate reference), held
        over the step, then wind and the ground as ``step`` has them
        (``vehicles.firmware_physics.servo_physics`` feeds ArduPilot's motor outputs through here)."""
        shape = self.batch + (Ch.COUNT,)
        u = commands
        if u.shape != shape or u.dtype != np.float64 or not u.flags.c_contiguous:
            u = np.ascontiguousarray(np.broadcast_to(commands, shape), dtype=np.float64)
        wind = self._wind_rows(1) if self._wind_on else self.plant.wind_rows()
        head = int(self.plant.delay.advance(1)[0])
        kernel.open_loop_grounded(self.plant.arrays(), self._loop, u.reshape(-1, Ch.COUNT), wind, head)

    def _heading_target(self, yaw_ref: FloatArray | None) -> tuple[FloatArray, FloatArray]:
        """(*batch,) the heading to turn to, unwrapped next to the current one (the short way
        round), and the mask of vehicles that follow their rate instead."""
        here = self.plant.state[..., Yaw.ANGLE, Ch.YAW]
        if yaw_ref is None:
            return np.zeros(self.batch), np.ones(self.batch, dtype=bool)
        yaw_ref = self._batched(np.asarray(yaw_ref, dtype=np.float64))
        use_rate = np.isnan(yaw_ref)
        return here + wrap_angle(np.where(use_rate, here, yaw_ref) - here), use_rate

    def _batched(self, x: FloatArray) -> FloatArray:
        """``x`` broadcast to (*batch); as it is when it has that shape (the vehicle's case)."""
        return x if x.shape == self.batch else np.broadcast_to(x, self.batch)

    def _constants(self) -> kernel.Constants:
        """The kernel's constants, derived again only when ``params`` is another object."""
        if self._constants_of is None or self._constants_of[0] is not self.params:
            self._constants_of = (self.params, self._derive_constants())
        return self._constants_of[1]

    def _derive_constants(self) -> kernel.Constants:
        g, lim, h = self.params.gains, self.params.limits, self.params.dt
        return kernel.Constants(
            velocity_kp=g.velocity_kp,
            velocity_gain=g.velocity_kp / g.velocity_ti_s * h,
            max_tilt=lim.max_tilt,
            tilt_kp=g.tilt_kp,
            tilt_kd=g.tilt_kd,
            climb_kp=g.climb_kp,
            climb_gain=g.climb_kp / g.climb_ti_s * h,
            max_thrust=self.params.vertical.max_thrust,
            yaw_gain=self.params.yaw.angle_gain,
            max_yaw_rate=self.params.yaw.max_rate,
        )

    def _flat_loop_arrays(self) -> kernel.LoopArrays:
        """Flat views (the kernel writes through them)."""
        return kernel.LoopArrays(
            *(
                np.reshape(a, (-1,) + a.shape[len(self.batch) :], copy=False)
                for a in (
                    self.velocity_integral,
                    self.climb_integral,
                    self.motors_on,
                    self._grounded,
                    self._lateral_velocity_before,
                    self._climb_before,
                )
            )
        )

    # ----------------------------------------------------------------- disturbances
    def _wind_rows(self, steps: int) -> FloatArray:
        """(steps, V, 6) the wind of each internal step: the mean wind plus the gusts (a
        first-order Gauss-Markov process per axis, advanced once per step)."""
        d, h = self.params.disturbances, self.params.dt
        decay = portable.exp(-h / d.gust_tc_s) if d.gust_std > 0 else 0.0
        kick = d.gust_std * np.sqrt(1.0 - decay * decay)
        rows = np.empty((steps,) + self.batch + (Ch.COUNT,))
        for s in range(steps):
            if d.gust_std > 0:
                self._gust = decay * self._gust + kick * self._normal(3)
            self.plant.set_wind(np.asarray(d.wind_ned) + self._gust)
            rows[s] = self.plant.wind
        return rows.reshape(steps, -1, Ch.COUNT)

    # ----------------------------------------------------------------- outputs
    @property
    def position_ned(self) -> FloatArray:
        """(*batch, 3) m."""
        x = self.plant.state
        out = np.empty(self.batch + (3,))
        out[..., :2] = x[..., Lateral.POS, Ch.LAT]
        out[..., 2] = -x[..., Vertical.ALT, Ch.VERT]
        return out

    def motion(self) -> tuple[FloatArray, FloatArray]:
        """(*batch, 3) ``position_ned`` and (*batch, 3) ``velocity_ned``, read in one compiled pass."""
        position, velocity = kernel.motion(self.plant.arrays().state)
        return position.reshape(self.batch + (3,)), velocity.reshape(self.batch + (3,))

    @property
    def velocity_ned(self) -> FloatArray:
        """(*batch, 3) m/s."""
        x = self.plant.state
        out = np.empty(self.batch + (3,))
        out[..., :2] = x[..., Lateral.VEL, Ch.LAT]
        out[..., 2] = -x[..., Vertical.VEL, Ch.VERT]
        return out

    @property
    def acceleration_ned(self) -> FloatArray:
        """(*batch, 3) m/s^2: mean acceleration over the last internal step."""
        x, h = self.plant.state, self.params.dt
        out = np.empty(self.batch + (3,))
        out[..., :2] = (x[..., Lateral.VEL, Ch.LAT] - self._lateral_velocity_before) / h
        out[..., 2] = -(x[..., Vertical.VEL, Ch.VERT] - self._climb_before) / h
        return out

    @property
    def yaw(self) -> FloatArray:
        """(*batch,) heading, rad, wrapped to [-pi, pi)."""
        return wrap_angle(self.plant.state[..., Yaw.ANGLE, Ch.YAW])

    @property
    def attitude(self) -> FloatArray:
        """(*batch, 3) roll, pitch, yaw in rad: the N/E tilts seen from the body's heading."""
        yaw = self.yaw
        return self._to_body(self.plant.state[..., Tilt.ANGLE, Ch.TILT], yaw, yaw)

    @property
    def body_rates(self) -> FloatArray:
        """(*batch, 3) roll, pitch, yaw rates, rad/s."""
        x = self.plant.state
        return self._to_body(x[..., Tilt.RATE, Ch.TILT], x[..., Yaw.RATE, Ch.YAW], self.yaw)

    def _to_body(self, tilt_ne: FloatArray, third: FloatArray, yaw: FloatArray) -> FloatArray:
        """(*batch, 3): N/E tilts (or rates) seen from the heading ``yaw``, then ``third``."""
        c, s = portable.ufunc("cos")(yaw), portable.ufunc("sin")(yaw)
        out = np.empty(self.batch + (3,))
        out[..., 0] = -s * tilt_ne[..., NORTH] + c * tilt_ne[..., EAST]
        out[..., 1] = -(c * tilt_ne[..., NORTH] + s * tilt_ne[..., EAST])
        out[..., 2] = third
        return out

    @property
    def thrust(self) -> FloatArray:
        """(*batch,) thrust / nominal hover thrust."""
        return self.plant.state[..., Vertical.F, Ch.VERT].copy()

    @property
    def on_ground(self) -> FloatArray:
        """(*batch,) bool: resting on the ground."""
        x = self.plant.state
        return (x[..., Vertical.ALT, Ch.VERT] <= 0.0) & (x[..., Vertical.VEL, Ch.VERT] <= 0.0)

    def measured(self) -> dict[str, FloatArray]:
        """Position, velocity and attitude as sensors report them (with the configured noise)."""
        out = {"position_ned": self.position_ned, "velocity_ned": self.velocity_ned, "attitude": self.attitude}
        return self.add_noise(out)

    def add_noise(self, true: dict[str, FloatArray], index: int | None = None) -> dict[str, FloatArray]:
        """``true`` (outputs of every vehicle, or (1, 1, 3) ones of the vehicle at flat batch
        ``index``) with the configured sensor noise, each vehicle's from its own generator."""
        d = self.params.disturbances
        if not d.noise_enabled:
            return true
        out = dict(true)
        for key, std in (
            ("position_ned", d.position_noise_std),
            ("velocity_ned", d.velocity_noise_std),
            ("attitude", d.attitude_noise_std),
        ):
            noise = (
                self._normal(3) if index is None else portable.standard_normal(self._rngs[index], 3).reshape(1, 1, 3)
            )
            out[key] = out[key] + std * noise
        return out

    def _normal(self, width: int) -> FloatArray:
        """(*batch, width) standard normal draws, each vehicle's from its own generator."""
        draws = np.stack([portable.standard_normal(g, width) for g in self._rngs])
        return draws.reshape(self.batch + (width,))
