"""The compiled kernel (``vehicles.dynamics.kernel``: blocks of vehicles stepped side by side in SIMD loops)
against a plain-Python reference, bit for bit.

The reference steps one vehicle at a time with Python floats: IEEE double arithmetic, correctly
rounded, no fused multiply-add, the same on every x86-64 CPU. It follows the model's definition
(``vehicles.dynamics.kernel``'s docstrings; the order of each sum as written there) and shares no code with
the kernel. Equal bits here mean the compiled code, whatever vector width this CPU gave it, computes
what the plain definition computes, so a recording made on one machine re-runs on another.

Every call the model makes into the kernel during a flight with everything that branches (motors
off, two mass classes in runs longer and shorter than a block, heading targets and rates, tilt and
thrust saturation, landings, resting on the ground, wind and gusts, steps under another
controller's commands) is checked: the reference steps copies of the arrays the kernel is given.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from vehicles.dynamics import kernel
from vehicles.dynamics.channels import SLOTS, Ch, Lateral, Tilt, Vertical, Yaw
from vehicles.dynamics.model import Multirotor
from vehicles.dynamics.model_params import Disturbances, VehicleParams


def _clip(value: float, lo: float, hi: float) -> float:
    if value < lo:
        return lo
    if value > hi:
        return hi
    return value


def _plant_step(p: kernel.PlantArrays, i: int, u: list[float], head: int, wind: np.ndarray, w: int) -> None:
    """One plant step of vehicle ``i`` (state and input history in place), Python floats."""
    m = int(p.mass_class[i])
    for c in range(Ch.COUNT):
        p.buffer[i, c, head] = u[c]
        t0, t1 = float(p.buffer[i, c, p.tap0[head, c]]), float(p.buffer[i, c, p.tap1[head, c]])
        s = [float(p.state[i, slot, c]) for slot in range(SLOTS)]
        for r in range(SLOTS):
            v = float(p.phi[m, 0, r, c]) * s[0]
            v += float(p.phi[m, 1, r, c]) * s[1]
            v += float(p.phi[m, 2, r, c]) * s[2]
            v += float(p.g0[m, r, c]) * t0
            v += float(p.g1[m, r, c]) * t1
            v += float(p.drift[m, r, c])
            if w >= 0:
                v += float(p.ge[m, r, c]) * float(wind[w, i, c])
            p.state[i, r, c] = v


def _ground(x: np.ndarray, was: bool, held: tuple[float, float]) -> bool:
    """The ground's contact on one vehicle's state (3, 6) after a step; whether it rests."""
    if float(x[Vertical.ALT, Ch.VERT]) > 0.0:
        return False
    x[Vertical.ALT, Ch.VERT] = 0.0
    if float(x[Vertical.VEL, Ch.VERT]) < 0.0:
        x[Vertical.VEL, Ch.VERT] = 0.0
    if was:
        x[Lateral.POS, Ch.LAT_N], x[Lateral.POS, Ch.LAT_E] = held
    x[Lateral.VEL, Ch.LAT_N] = x[Lateral.VEL, Ch.LAT_E] = 0.0
    x[:, Ch.TILT_N] = x[:, Ch.TILT_E] = 0.0
    return True


def _remember(loop: kernel.LoopArrays, x: np.ndarray, i: int) -> tuple[float, float]:
    loop.lateral_before[i] = x[Lateral.VEL, Ch.LAT_N], x[Lateral.VEL, Ch.LAT_E]
    loop.climb_before[i] = x[Vertical.VEL, Ch.VERT]
    return float(x[Lateral.POS, Ch.LAT_N]), float(x[Lateral.POS, Ch.LAT_E])


def _commands(
    k: kernel.Constants, x: np.ndarray, loop: kernel.LoopArrays, ref: kernel.References, i: int
) -> list[float]:
    """The controllers' plant inputs for vehicle ``i``, updating its integrals."""
    on = bool(loop.motors_on[i])
    gate = 1.0 if on else 0.0
    err_n = float(ref.velocity[i, 0]) - float(x[Lateral.VEL, Ch.LAT_N])
    err_e = float(ref.velocity[i, 1]) - float(x[Lateral.VEL, Ch.LAT_E])
    raw_n = k.velocity_kp * err_n + float(loop.velocity_integral[i, 0])
    raw_e = k.velocity_kp * err_e + float(loop.velocity_integral[i, 1])
    norm = math.sqrt(raw_n * raw_n + raw_e * raw_e)
    if norm > k.max_tilt:
        tilt_n, tilt_e = raw_n * (k.max_tilt / norm), raw_e * (k.max_tilt / norm)
    else:
        tilt_n, tilt_e = raw_n, raw_e
        if on:
            loop.velocity_integral[i] = (
                float(loop.velocity_integral[i, 0]) + k.velocity_gain * err_n,
                float(loop.velocity_integral[i, 1]) + k.velocity_gain * err_e,
            )
    err = -float(ref.velocity[i, 2]) - float(x[Vertical.VEL, Ch.VERT])
    raw = 1.0 + k.climb_kp * err + float(loop.climb_integral[i])
    thrust = _clip(raw, 0.0, k.max_thrust)
    if on and (raw == thrust or (raw > thrust) == (err < 0.0)):
        loop.climb_integral[i] = float(loop.climb_integral[i]) + k.climb_gain * err
    if ref.use_rate[i]:
        yaw_rate = float(ref.yaw_rate[i])
    else:
        turn = k.yaw_gain * (float(ref.yaw_target[i]) - float(x[Yaw.ANGLE, Ch.YAW]))
        yaw_rate = _clip(turn, -k.max_yaw_rate, k.max_yaw_rate)
    u = [0.0] * Ch.COUNT
    for c, tilt in ((Ch.TILT_N, tilt_n), (Ch.TILT_E, tilt_e)):
        u[c] = (k.tilt_kp * (tilt - float(x[Tilt.ANGLE, c])) - k.tilt_kd * float(x[Tilt.RATE, c])) * gate
    u[Ch.LAT_N], u[Ch.LAT_E] = float(x[Tilt.ANGLE, Ch.TILT_N]), float(x[Tilt.ANGLE, Ch.TILT_E])
    u[Ch.VERT], u[Ch.YAW] = thrust * gate, yaw_rate
    return u


def reference_closed_loop(
    p: kernel.PlantArrays,
    loop: kernel.LoopArrays,
    ref: kernel.References,
    k: kernel.Constants,
    wind: np.ndarray,
    heads: np.ndarray,
) -> None:
    """``kernel.closed_loop`` one vehicle and one step at a time, in place."""
    rows = wind.shape[0]
    for i in range(p.state.shape[0]):
        for s, head in enumerate(heads):
            x = p.state[i]
            u = _commands(k, x, loop, ref, i)
            held = _remember(loop, x, i)
            _plant_step(p, i, u, int(head), wind, min(s, rows - 1))
            loop.grounded[i] = _ground(x, bool(loop.grounded[i]), held)
            if loop.grounded[i]:
                loop.velocity_integral[i] = 0.0


def reference_open_loop_grounded(
    p: kernel.PlantArrays, loop: kernel.LoopArrays, u: np.ndarray, wind: np.ndarray, head: int
) -> None:
    """``kernel.open_loop_grounded`` one vehicle at a time, in place."""
    for i in range(p.state.shape[0]):
        held = _remember(loop, p.state[i], i)
        _plant_step(p, i, [float(v) for v in u[i]], head, wind, wind.shape[0] - 1)
        loop.grounded[i] = _ground(p.state[i], bool(loop.grounded[i]), held)


def _copies(p: kernel.PlantArrays, loop: kernel.LoopArrays) -> tuple[kernel.PlantArrays, kernel.LoopArrays]:
    return kernel.PlantArrays(*(np.array(a) for a in p)), kernel.LoopArrays(*(np.array(a) for a in loop))


def _same(a: tuple[np.ndarray, ...], b: tuple[np.ndarray, ...]) -> bool:
    return all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


class Checked:
    """Wraps the kernel's entry points: each call also runs the reference on copies of its
    arrays, and the results must agree bit for bit."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.calls = {"closed": 0, "open": 0}
        self._closed, self._open = kernel.closed_loop, kernel.open_loop_grounded
        monkeypatch.setattr(kernel, "closed_loop", self.closed_loop)
        monkeypatch.setattr(kernel, "open_loop_grounded", self.open_loop_grounded)

    def closed_loop(
        self,
        p: kernel.PlantArrays,
        loop: kernel.LoopArrays,
        ref: kernel.References,
        k: kernel.Constants,
        wind: np.ndarray,
        heads: np.ndarray,
    ) -> None:
        rp, rloop = _copies(p, loop)
        reference_closed_loop(rp, rloop, ref, k, wind, heads)
        self._closed(p, loop, ref, k, wind, heads)
        assert _same(p, rp) and _same(loop, rloop), f"closed-loop call {self.calls['closed']}"
        self.calls["closed"] += 1

    def open_loop_grounded(
        self, p: kernel.PlantArrays, loop: kernel.LoopArrays, u: np.ndarray, wind: np.ndarray, head: int
    ) -> None:
        rp, rloop = _copies(p, loop)
        reference_open_loop_grounded(rp, rloop, u, wind, head)
        self._open(p, loop, u, wind, head)
        assert _same(p, rp) and _same(loop, rloop), f"open-loop call {self.calls['open']}"
        self.calls["open"] += 1


def _mixed_model(windy: bool) -> tuple[Multirotor, np.random.Generator]:
    """150 vehicles: the first 80 of one mass class (a full block and a part of one), the rest
    alternating between two classes in short runs; a fifth with motors off; half on the ground."""
    rng = np.random.default_rng(11)
    d = Disturbances(wind_ned=(3.0, -2.0, 0.5), gust_std=1.0, seed=4) if windy else Disturbances()
    m = Multirotor(VehicleParams(disturbances=d), batch=(150,))
    pos = np.zeros((150, 3))
    pos[::2, 2] = -rng.uniform(0.5, 5.0, 75)
    m.reset(position_ned=pos)
    m.motors_on[...] = rng.random(150) < 0.8
    payload = np.zeros(150)
    payload[80:] = np.repeat(rng.random(14) < 0.5, 5)[:70] * 0.4
    m.set_payload(payload)
    return m, rng


@pytest.mark.parametrize("windy", [False, True])
def test_the_kernel_computes_what_the_plain_python_reference_does(monkeypatch: pytest.MonkeyPatch, windy: bool) -> None:
    checked = Checked(monkeypatch)
    m, rng = _mixed_model(windy)
    for t in range(24):
        if t % 6 == 5:
            m.step_open_loop(rng.uniform(-0.5, 1.5, (150, Ch.COUNT)))
            continue
        ref = rng.uniform(-12, 12, (150, 3))
        ref[:, 2] = rng.uniform(-3, 3, 150)
        yaw = np.where(rng.random(150) < 0.5, np.nan, rng.uniform(-4, 4, 150))
        m.step(ref, rng.uniform(-2, 2, 150), yaw, steps=int(rng.integers(1, 12)))
    assert checked.calls == {"closed": 20, "open": 4}
    assert m._grounded.any() and not m._grounded.all()  # both sides of the ground's branch were taken


def test_the_comparison_is_exact(monkeypatch: pytest.MonkeyPatch) -> None:
    """A kernel one unit in the last place off in one coefficient is caught."""
    compiled = kernel.closed_loop

    def nudged(
        p: kernel.PlantArrays,
        loop: kernel.LoopArrays,
        ref: kernel.References,
        k: kernel.Constants,
        wind: np.ndarray,
        heads: np.ndarray,
    ) -> None:

        saved = p.phi[0, 0, 0, Ch.LAT_N]
        p.phi[0, 0, 0, Ch.LAT_N] = np.nextafter(saved, 2.0)
        compiled(p, loop, ref, k, wind, heads)
        p.phi[0, 0, 0, Ch.LAT_N] = saved

    monkeypatch.setattr(kernel, "closed_loop", nudged)
    Checked(monkeypatch)
    m, _ = _mixed_model(windy=False)
    with pytest.raises(AssertionError, match="closed-loop call 0"):
        m.step(np.full((150, 3), 2.0), steps=30)
