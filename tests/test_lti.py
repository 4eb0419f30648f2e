"""The open-loop channels equal their continuous transfer functions at the sample instants."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal
from scipy.linalg import expm

from vehicles.lti import DelayLine, DelaySplit, discretize
from vehicles.params import GRAVITY, VehicleParams
from vehicles.plant import Lateral, Plant, Tilt, Vertical, Yaw

P = VehicleParams()
H = P.dt
STEPS = 600


def continuous_step(num: list[float], den: list[float], tau: float, t: np.ndarray) -> np.ndarray:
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


def test_tilt_channel_matches_soiptd() -> None:
    att = P.attitude
    plant = Plant(P, (1,))
    angle = []
    for _ in range(STEPS):
        plant.tilt.step(np.array([[1.0, 0.0]]))
        angle.append(plant.tilt.state[0, 0, Tilt.ANGLE])
    den = np.polymul([att.propulsion_tc_s, 1.0], np.polymul([att.drag_tc_s, 1.0], [1.0, 0.0]))
    assert_matches(np.array(angle), continuous_step([att.gain], den, att.delay_s, times()))


def test_lateral_channel_matches_integrator_with_drag() -> None:
    lat = P.lateral
    plant = Plant(P, (1,))
    pos, vel = [], []
    for _ in range(STEPS):
        plant.lateral.step(np.array([[0.1, 0.0]]), plant.lateral_exo)
        pos.append(plant.lateral.state[0, 0, Lateral.POS])
        vel.append(plant.lateral.state[0, 0, Lateral.VEL])
    t = times()
    assert_matches(np.array(pos), continuous_step([0.1 * lat.gain], [lat.drag_tc_s, 1.0, 0.0], lat.delay_s, t))
    assert_matches(np.array(vel), continuous_step([0.1 * lat.gain], [lat.drag_tc_s, 1.0], lat.delay_s, t))


def test_vertical_channel_matches_from_hover_trim() -> None:
    vert = P.vertical
    plant = Plant(P, (1,))
    plant.vertical.state[..., Vertical.F] = 1.0
    plant.vertical.delay.fill(1.0)
    climb, alt = [], []
    for _ in range(STEPS):
        plant.vertical.step(np.array([[1.2]]), plant.vertical_exo)
        climb.append(plant.vertical.state[0, 0, Vertical.VEL])
        alt.append(plant.vertical.state[0, 0, Vertical.ALT])
    k = 0.2 * GRAVITY * vert.drag_tc_s
    den = np.polymul([vert.propulsion_tc_s, 1.0], [vert.drag_tc_s, 1.0])
    t = times()
    assert_matches(np.array(climb), continuous_step([k], den, vert.delay_s, t))
    assert_matches(np.array(alt), continuous_step([k], np.polymul(den, [1.0, 0.0]), vert.delay_s, t))


def test_yaw_channel_matches_first_order_integrator() -> None:
    plant = Plant(P, (1,))
    heading = []
    for _ in range(STEPS):
        plant.yaw.step(np.array([[0.5]]))
        heading.append(plant.yaw.state[0, 0, Yaw.ANGLE])
    assert_matches(np.array(heading), continuous_step([0.5], [P.yaw.rate_tc_s, 1.0, 0.0], 0.0, times()))


@pytest.mark.parametrize("tau", [0.0, 0.004, 0.01, 0.0180, 0.0223, 0.05])
def test_delays_are_exact(tau: float) -> None:
    """Nothing moves before tau; a fractional delay splits the first step exactly."""
    a = np.array([[0.0]])
    d = discretize(a, np.array([1.0]), np.zeros((1, 1)), tau, H)
    line = DelayLine((1,), d.delay.steps)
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


def test_delay_line_history() -> None:
    line = DelayLine((1,), 2)
    for k in range(5):
        line.push(np.array([float(k)]))
    np.testing.assert_array_equal(line.history[:, 0], [2.0, 3.0, 4.0])
