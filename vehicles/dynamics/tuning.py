"""Controller gains derived from MRFT experiments run on the model itself.

The modified relay feedback test (MRFT, Boiko) makes a loop oscillate at the frequency where the
plant's phase is ``-180 deg + asin(beta)``; the oscillation's amplitude ``a0`` and frequency
``w0`` give the plant's gain there, ``|G(j w0)| = pi a0 / (4 h)`` for a relay of amplitude ``h``.
The DNN-MRFT tuning rules (reference/vehicle-model.md) then set

    Kp = c1 / |G(j w0)|,   Td = c3 * 2 pi / w0,   Kd = Kp Td

for the attitude PD (beta = -0.73, c1 = 0.3849, c3 = 0.3817). The velocity loops are PI with
beta = 0.1512, c1 = 0.3849, which puts the MRFT point at a gain margin of 1/c1 (8.3 dB). The
reference gives no integral constant; the integral time is Tyreus-Luyben's ``Ti = 2.2 T0`` of the
oscillation period ``T0`` (Luyben's relay-feedback "ATV" tuning). Ziegler-Nichols' ``T0 / 1.2``
was tried first: it leaves a 30 deg phase margin and 56 % overshoot on a 1 m/s step.

The experiments run on the exact discrete plant at the model's step, so the sampling is part of
what is measured. ``python -m vehicles.dynamics.tuning`` prints the gains and the loops' margins; the
defaults in ``vehicles.dynamics.model_params.Gains`` are its output, checked by ``tests/test_tuning.py``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from vehicles.dynamics.lti import Discretized
from vehicles.dynamics.model_params import Gains, VehicleParams
from vehicles.dynamics.plant import Ch, Lateral, Plant, Tilt, Vertical, channel_discretization

ATTITUDE_RULE = (-0.73, 0.3849, 0.3817)
"""(beta, c1, c3) of the inner-loop PD rule."""
VELOCITY_RULE = (0.1512, 0.3849)
"""(beta, c1) of the velocity-loop PI rule."""
TYREUS_LUYBEN_TI = 2.2
"""Ti / T0 of the Tyreus-Luyben PI rule."""


class Mrft:
    """The modified relay: switches ``beta`` of the last extreme past zero (lag for beta > 0,
    lead for beta < 0), so the loop oscillates where the plant's phase is -180 + asin(beta)."""

    def __init__(self, beta: float, amplitude: float) -> None:
        self.beta = beta
        self.amplitude = amplitude
        self.output = amplitude
        self._extreme = 0.0

    def __call__(self, error: float) -> float:
        if self.output > 0:
            self._extreme = max(self._extreme, error)
            if error < self._extreme and error <= -self.beta * self._extreme:
                self.output, self._extreme = -self.amplitude, error
        else:
            self._extreme = min(self._extreme, error)
            if error > self._extreme and error >= -self.beta * self._extreme:
                self.output, self._extreme = self.amplitude, error
        return self.output


@dataclass(frozen=True)
class Oscillation:
    """What an MRFT experiment measured."""

    amplitude: float
    """a0: half the peak-to-peak output, in output units."""
    period_s: float
    """T0 = 2 pi / w0."""
    relay: float
    """h: relay amplitude."""

    @property
    def plant_gain(self) -> float:
        """|G(j w0)| from the describing function of the relay."""
        return math.pi * self.amplitude / (4.0 * self.relay)


def run_mrft(
    step: Callable[[float], float],
    beta: float,
    relay: float,
    dt: float,
    duration_s: float = 30.0,
    measure_periods: int = 20,
) -> Oscillation:
    """Close ``step`` (input -> output after one step) with the MRFT around a zero reference."""
    mrft = Mrft(beta, relay)
    y, ys, switches = 0.0, [], []
    for k in range(int(duration_s / dt)):
        before = mrft.output
        u = mrft(-y)
        if u > 0 > before:
            switches.append(k)
        y = step(u)
        ys.append(y)
    if len(switches) < measure_periods + 2:
        raise RuntimeError("MRFT did not settle into an oscillation")
    first = switches[-measure_periods - 1]
    window = np.asarray(ys[first : switches[-1]])
    period = (switches[-1] - first) * dt / measure_periods
    return Oscillation(amplitude=float(window.max() - window.min()) / 2.0, period_s=period, relay=relay)


def _open_loop(params: VehicleParams) -> tuple[Plant, np.ndarray]:
    """A plant of one vehicle and its input vector (1, 6)."""
    return Plant(params, (1,)), np.zeros((1, Ch.COUNT))


def _attitude_experiment(params: VehicleParams) -> Callable[[float], float]:
    plant, u = _open_loop(params)

    def step(cmd: float) -> float:
        u[0, Ch.TILT_N] = cmd
        plant.step(u)
        return float(plant.state[0, Tilt.ANGLE, Ch.TILT_N])

    return step


def _velocity_experiment(params: VehicleParams, tilt_kp: float, tilt_kd: float) -> Callable[[float], float]:
    plant, u = _open_loop(params)

    def step(tilt_ref: float) -> float:
        tilt = plant.state[0, :, Ch.TILT_N]
        u[0, Ch.TILT_N] = tilt_kp * (tilt_ref - tilt[Tilt.ANGLE]) - tilt_kd * tilt[Tilt.RATE]
        u[0, Ch.LAT_N] = tilt[Tilt.ANGLE]
        plant.step(u)
        return float(plant.state[0, Lateral.VEL, Ch.LAT_N])

    return step


def _climb_experiment(params: VehicleParams) -> Callable[[float], float]:
    plant, u = _open_loop(params)
    plant.state[0, Vertical.F, Ch.VERT] = 1.0
    plant.fill_inputs(Ch.VERT, 1.0)

    def step(du: float) -> float:
        u[0, Ch.VERT] = 1.0 + du
        plant.step(u)
        return float(plant.state[0, Vertical.VEL, Ch.VERT])

    return step


@dataclass(frozen=True)
class Tuning:
    gains: Gains
    attitude: Oscillation
    velocity: Oscillation
    climb: Oscillation


def derive_gains(params: VehicleParams | None = None) -> Tuning:
    """Run the three MRFT experiments in cascade order and apply the rules."""
    p = params if params is not None else VehicleParams()
    beta, c1, c3 = ATTITUDE_RULE
    att = run_mrft(_attitude_experiment(p), beta, relay=0.1, dt=p.dt, duration_s=10.0)
    tilt_kp = c1 / att.plant_gain
    tilt_kd = tilt_kp * c3 * att.period_s
    beta_v, c1_v = VELOCITY_RULE
    vel = run_mrft(_velocity_experiment(p, tilt_kp, tilt_kd), beta_v, relay=0.05, dt=p.dt)
    climb = run_mrft(_climb_experiment(p), beta_v, relay=0.05, dt=p.dt, duration_s=10.0)
    gains = Gains(
        tilt_kp=tilt_kp,
        tilt_kd=tilt_kd,
        velocity_kp=c1_v / vel.plant_gain,
        velocity_ti_s=TYREUS_LUYBEN_TI * vel.period_s,
        climb_kp=c1_v / climb.plant_gain,
        climb_ti_s=TYREUS_LUYBEN_TI * climb.period_s,
    )
    return Tuning(gains=gains, attitude=att, velocity=vel, climb=climb)


# --------------------------------------------------------------------------- margins
def frequency_response(d: Discretized, w: np.ndarray, h: float) -> np.ndarray:
    """Discrete frequency response of every state to the delayed input: (len(w), n) complex."""
    z = np.exp(1j * w * h)
    n = d.phi.shape[-1]
    drive = d.g0 * z[:, None] ** (-(d.delay.steps - 1)) + d.g1 * z[:, None] ** (-d.delay.steps)
    return np.linalg.solve(z[:, None, None] * np.eye(n) - d.phi, drive[..., None])[..., 0]


@dataclass(frozen=True)
class Margins:
    gain_margin_db: float
    phase_margin_deg: float
    crossover_hz: float


def margins(loop: np.ndarray, w: np.ndarray) -> Margins:
    """Gain and phase margins of an open-loop response ``loop`` sampled at ``w`` (rad/s)."""
    mag, phase = np.abs(loop), np.unwrap(np.angle(loop))
    cross = np.flatnonzero((mag[:-1] >= 1.0) & (mag[1:] < 1.0))
    pm = math.degrees(phase[cross[0]] + math.pi) if cross.size else math.inf
    wc = w[cross[0]] / (2 * math.pi) if cross.size else 0.0
    below = np.flatnonzero((phase[:-1] > -math.pi) & (phase[1:] <= -math.pi))
    gm = -20 * math.log10(mag[below[0]]) if below.size else math.inf
    return Margins(gain_margin_db=gm, phase_margin_deg=pm, crossover_hz=wc)


def loop_margins(params: VehicleParams | None = None) -> dict[str, Margins]:
    """Margins of the attitude, horizontal-velocity and climb loops with ``params.gains``."""
    p = params if params is not None else VehicleParams()
    g, h = p.gains, p.dt
    w = np.logspace(-2, math.log10(math.pi / h * 0.999), 4000)
    z = np.exp(1j * w * h)
    tilt = frequency_response(channel_discretization(p, Ch.TILT_N), w, h)
    att_loop = g.tilt_kp * tilt[:, Tilt.ANGLE] + g.tilt_kd * tilt[:, Tilt.RATE]
    inner_closed = g.tilt_kp * tilt[:, Tilt.ANGLE] / (1.0 + att_loop)
    lat = frequency_response(channel_discretization(p, Ch.LAT_N), w, h)[:, Lateral.VEL]
    vel_pi = g.velocity_kp * (1.0 + h / (g.velocity_ti_s * (z - 1.0)))
    vert = frequency_response(channel_discretization(p, Ch.VERT), w, h)[:, Vertical.VEL]
    climb_pi = g.climb_kp * (1.0 + h / (g.climb_ti_s * (z - 1.0)))
    return {
        "attitude": margins(att_loop, w),
        "velocity": margins(vel_pi * inner_closed * lat, w),
        "climb": margins(climb_pi * vert, w),
    }


MIN_GAIN_MARGIN_DB = 2.0
MIN_PHASE_MARGIN_DEG = 10.0
"""What every loop must keep for a gain to be accepted: at the edge of stability (0 dB, 0 deg) a
loop rings for ever, and a little beyond it the attitude diverges (pitch -240 rad was seen)."""
TUNABLE = ("tilt_kp", "tilt_kd", "velocity_kp", "velocity_ti_s", "climb_kp", "climb_ti_s")
"""The ``Gains`` a ground station may set (``SIM_*`` parameters)."""


def stability_problem(params: VehicleParams) -> str | None:
    """Why ``params.gains`` do not keep every loop stable with ``MIN_*`` margins, or None."""
    for loop, m in loop_margins(params).items():
        if not (m.gain_margin_db >= MIN_GAIN_MARGIN_DB and m.phase_margin_deg >= MIN_PHASE_MARGIN_DEG):
            return (
                f"the {loop} loop would keep {m.gain_margin_db:.1f} dB / {m.phase_margin_deg:.0f} deg "
                f"of margin (needs {MIN_GAIN_MARGIN_DB:g} dB / {MIN_PHASE_MARGIN_DEG:g} deg)"
            )
    return None


def stable_range(
    attr: str, params: VehicleParams | None = None, span: float = 100.0, bisections: int = 12
) -> tuple[float, float]:
    """The interval of one gain, the others as in ``params``, in which ``stability_problem`` finds
    nothing: outward from the default by factors of 1.25 until it fails (or ``span`` times the
    default), then bisected on a log scale."""
    p = params if params is not None else VehicleParams()
    default = getattr(p.gains, attr)

    def ok(value: float) -> bool:
        return stability_problem(p.with_gains(replace(p.gains, **{attr: value}))) is None

    bounds = []
    for direction in (-1.0, 1.0):
        inside, factor = default, 1.25
        while factor <= span and ok(default * factor**direction):
            inside, factor = default * factor**direction, factor * 1.25
        if factor > span:
            bounds.append(inside)
            continue
        outside = default * factor**direction
        for _ in range(bisections):
            mid = math.sqrt(inside * outside)
            inside, outside = (mid, outside) if ok(mid) else (inside, mid)
        bounds.append(inside)
    return bounds[0], bounds[1]


def main() -> None:
    p = VehicleParams()
    t = derive_gains(p)
    print(f"MRFT at dt = {p.dt} s")
    for name, osc in (("attitude", t.attitude), ("velocity", t.velocity), ("climb", t.climb)):
        print(f"  {name:9s} a0 = {osc.amplitude:.5g}  T0 = {osc.period_s:.4f} s  |G(jw0)| = {osc.plant_gain:.5g}")
    print(f"derived: {t.gains}")
    for name, m in loop_margins(p.with_gains(t.gains)).items():
        print(
            f"  {name:9s} GM = {m.gain_margin_db:5.1f} dB  PM = {m.phase_margin_deg:5.1f} deg  "
            f"crossover = {m.crossover_hz:.3f} Hz"
        )
    print(f"ranges keeping {MIN_GAIN_MARGIN_DB:g} dB / {MIN_PHASE_MARGIN_DEG:g} deg in every loop (others at default):")
    for attr in TUNABLE:
        lo, hi = stable_range(attr, p)
        print(f"  {attr:14s} [{lo:.4g}, {hi:.4g}]")


if __name__ == "__main__":
    main()
