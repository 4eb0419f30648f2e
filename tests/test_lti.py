"""The open-loop channels equal their continuous transfer functions at the sample instants."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pytest
from scipy import signal
from scipy.linalg import expm

from vehicles.dynamics.lti import DelayLine, DelaySplit, discretize
from vehicles.dynamics.model_params import GRAVITY, VehicleParams
from vehicles.dynamics.plant import Ch, Lateral, Plant, Tilt, Vertical, Yaw

P = VehicleParams()
H = P.dt
STEPS = 600


def continuous_step(num: npt.ArrayLike, den: npt.ArrayLike, tau: float, t: np.ndarray) -> np.ndarray:
    """Step response of num/den * e^{-tau s} at times t (zero before tau).

    Evaluated directly at each instant, y(t) = C int_0^{t - tau} e^{A s} ds B, from scipy's own
    state-space realization of the transfer function: no recursion, no shared code with the model.
    """
    a, b, c, _ = signal.tf2ss(num, den)
    n = a.shape[0]
    aug = np.zeros((n + 1, n + 1))
    aug[:n, :n], aug[:n, n:] = a, b
    out = np.zeros_like(t)
    for i, ti in enumerate(t - tau):
        if ti > 0:
            out[i] = (c @ expm(aug * ti)[:n, n:])[0, 0]
    return out


def assert_matches(discrete: np.ndarray, continuous: np.ndarray) -> None:
    scale = np.max(np.abs(continuous))
    np.testing.assert_allclose(discrete, continuous, rtol=1e-6, atol=1e-9 * scale)


def times() -> np.ndarray:
    return np.arange(1, STEPS + 1) * H


def drive(channel: int, value: float, slots: tuple[int, ...], trim: float = 0.0) -> list[np.ndarray]:
    """Step one channel of an open-loop plant with a constant input; record the given slots."""
    plant = Plant(P, (1,))
    u = np.zeros((1, Ch.COUNT))
    if trim:
        plant.state[0, Vertical.F, channel] = trim
        plant.fill_inputs(channel, trim)
    u[0, channel] = value
    out: list[list[float]] = [[] for _ in slots]
    for _ in range(STEPS):
        plant.step(u)
        for rec, slot in zip(out, slots):
            rec.append(plant.state[0, slot, channel])
    return [np.array(r) for r in out]


def test_tilt_channel_matches_soiptd() -> None:
    att = P.attitude
    (angle,) = drive(Ch.TILT_N, 1.0, (Tilt.ANGLE,))
    den = np.polymul([att.propulsion_tc_s, 1.0], np.polymul([att.drag_tc_s, 1.0], [1.0, 0.0]))
    assert_matches(angle, continuous_step([att.gain], den, att.delay_s, times()))


def test_lateral_channel_matches_integrator_with_drag() -> None:
    lat = P.lateral
    pos, vel = drive(Ch.LAT_E, 0.1, (Lateral.POS, Lateral.VEL))
    t = times()
    assert_matches(pos, continuous_step([0.1 * lat.gain], [lat.drag_tc_s, 1.0, 0.0], lat.delay_s, t))
    assert_matches(vel, continuous_step([0.1 * lat.gain], [lat.drag_tc_s, 1.0], lat.delay_s, t))


def test_vertical_channel_matches_from_hover_trim() -> None:
    vert = P.vertical
    climb, alt = drive(Ch.VERT, 1.2, (Vertical.VEL, Vertical.ALT), trim=1.0)
    k = 0.2 * GRAVITY * vert.drag_tc_s
    den = np.polymul([vert.propulsion_tc_s, 1.0], [vert.drag_tc_s, 1.0])
    t = times()
    assert_matches(climb, continuous_step([k], den, vert.delay_s, t))
    assert_matches(alt, continuous_step([k], np.polymul(den, [1.0, 0.0]), vert.delay_s, t))


def test_yaw_channel_matches_first_order_integrator() -> None:
    (heading,) = drive(Ch.YAW, 0.5, (Yaw.ANGLE,))
    assert_matches(heading, continuous_step([0.5], [P.yaw.rate_tc_s, 1.0, 0.0], 0.0, times()))


@pytest.mark.parametrize("masses", [(1.0, 1.0), (1.0, 1.3)], ids=["shared", "per-vehicle"])
def test_channels_do_not_leak_into_each_other(masses: tuple[float, float]) -> None:
    driven, idle = Plant(P, (2,)), Plant(P, (2,))
    driven.set_mass_ratio(np.array(masses))
    idle.set_mass_ratio(np.array(masses))
    u = np.zeros((2, Ch.COUNT))
    u[:, Ch.TILT_N] = 1.0
    for _ in range(100):
        driven.step(u)
        idle.step(np.zeros((2, Ch.COUNT)))  # only gravity acts
    others = [k for k in range(Ch.COUNT) if k != Ch.TILT_N]
    assert np.array_equal(driven.state[..., others], idle.state[..., others])
    assert np.count_nonzero(driven.state[..., Ch.TILT_N]) > 0


@pytest.mark.parametrize("tau", [0.0, 0.004, 0.01, 0.0180, 0.0223, 0.05])
def test_delays_are_exact(tau: float) -> None:
    """Nothing moves before tau; a fractional delay splits the first step exactly."""
    d = discretize(np.array([[0.0]]), np.array([1.0]), np.zeros((1, 1)), tau, H)
    line = DelayLine((), [d.delay.steps])
    x, out = np.zeros(1), []
    for _ in range(10):
        tap0, tap1 = line.push(np.ones(1))
        x = d.phi @ x + d.g0 * tap0 + d.g1 * tap1
        out.append(float(x[0]))
    expected = np.maximum(0.0, np.arange(1, 11) * H - tau)  # integrator: area of the delayed step
    np.testing.assert_allclose(out, expected, atol=1e-15)


def test_delay_split() -> None:
    assert DelaySplit.of(0.0, 0.01) == DelaySplit(0, 0.01)
    assert DelaySplit.of(0.02, 0.01).steps == 2
    split = DelaySplit.of(0.0223, 0.01)
    assert split.steps == 3 and split.frac == pytest.approx(0.0023)


def test_delay_line_taps_per_channel() -> None:
    line = DelayLine((1,), [0, 1, 3])
    for k in range(6):
        tap0, tap1 = line.push(np.array([[k, 10 + k, 20 + k]], dtype=float))
    np.testing.assert_array_equal(tap0[0], [5, 15, 23])  # u[k-d+1]
    np.testing.assert_array_equal(tap1[0], [5, 14, 22])  # u[k-d]
    np.testing.assert_array_equal(line.history(2)[0], [22, 23, 24, 25])
