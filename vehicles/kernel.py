"""The model's internal steps, compiled with numba: the one implementation of stepping.

``Multirotor.step`` (controllers, plant, ground) and ``Plant.step`` (the open-loop plant) call
these with their arrays flat over the batch: V = prod(batch) vehicles, the first axis of every
array. Each vehicle is stepped on its own, in the same order of floating-point operations
whatever the batch (no BLAS, no reassociation: numba's default IEEE arithmetic), so a batch of
one and a batch of many agree bit for bit. Large batches run on every core, small ones in the
calling thread (starting the thread pool costs more than a vehicle process's whole step).

Layouts (``vehicles.plant``): ``state`` (V, 3 slots, 6 channels); the discrete matrices per
mass class, ``phi`` (U, 3 from-slot, 3 to-slot, 6 channels) with ``next[r, c] = sum_j
phi[u, j, r, c] * state[j, c] + ...``, ``g0``, ``g1``, ``ge``, ``drift`` (U, 3, 6); the input
history ``buffer`` (V, 6 channels, L) with the taps of every head position, ``tap0``/``tap1``
(L, 6).
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np

from contracts import portable
from vehicles.channels import SLOTS, Ch, Lateral, Tilt, Vertical, Yaw

# The indices as plain ints, which numba compiles in as constants.
CHANNELS, TILT_N, TILT_E, LAT_N, LAT_E, VERT, YAW = Ch.COUNT, Ch.TILT_N, Ch.TILT_E, Ch.LAT_N, Ch.LAT_E, Ch.VERT, Ch.YAW
TILT_RATE, TILT_ANGLE = Tilt.RATE, Tilt.ANGLE
LAT_VEL, LAT_POS = Lateral.VEL, Lateral.POS
VERT_VEL, VERT_ALT = Vertical.VEL, Vertical.ALT
YAW_ANGLE = Yaw.ANGLE

PARALLEL_FROM = 512
"""Vehicle-steps per call from which the batch is split over the cores."""
SPANS = 64
"""Spans of vehicles the parallel loop hands out (a few per core evens out their load)."""


class Constants(NamedTuple):
    """The controllers' gains and limits, per internal step."""

    velocity_kp: float
    velocity_gain: float
    """kp / Ti * dt of the horizontal velocity PI."""
    max_tilt: float
    tilt_kp: float
    tilt_kd: float
    climb_kp: float
    climb_gain: float
    """kp / Ti * dt of the vertical velocity PI."""
    max_thrust: float
    yaw_gain: float
    max_yaw_rate: float


class PlantArrays(NamedTuple):
    """The plant's state, matrices and input history (views of ``Plant``'s arrays)."""

    state: np.ndarray
    phi: np.ndarray
    g0: np.ndarray
    g1: np.ndarray
    ge: np.ndarray
    drift: np.ndarray
    mass_class: np.ndarray
    """(V,) int: each vehicle's index into the matrices' first axis."""
    buffer: np.ndarray
    tap0: np.ndarray
    tap1: np.ndarray


class LoopArrays(NamedTuple):
    """What the controllers and the ground keep between steps (views of ``Multirotor``'s)."""

    velocity_integral: np.ndarray
    """(V, 2)"""
    climb_integral: np.ndarray
    motors_on: np.ndarray
    """(V,) bool"""
    grounded: np.ndarray
    """(V,) bool: resting on the ground after the last step."""
    lateral_before: np.ndarray
    """(V, 2) horizontal velocity before the last step."""
    climb_before: np.ndarray


class References(NamedTuple):
    """What the vehicles are asked for over the call."""

    velocity: np.ndarray
    """(V, 3) NED, m/s, limits applied."""
    yaw_rate: np.ndarray
    """(V,) rad/s, limits applied; followed where ``use_rate``."""
    yaw_target: np.ndarray
    """(V,) heading to turn to, rad, unwrapped next to the current one."""
    use_rate: np.ndarray
    """(V,) bool"""


@numba.njit(inline="always")
def _clip(value: float, lo: float, hi: float) -> float:
    """``min(max(value, lo), hi)``, NaN passing through (numba's ``min``/``max`` are slow here)."""
    if value < lo:
        return lo
    if value > hi:
        return hi
    return value


@numba.njit(inline="always")
def _plant_vehicle(
    x: np.ndarray,
    buffer: np.ndarray,
    p: PlantArrays,
    k: int,
    u: np.ndarray,
    head: int,
    wind: np.ndarray,
    i: int,
    w: int,
) -> None:
    """One step of vehicle ``i``'s six channels, in place: its state ``x`` (3, 6) and input
    history ``buffer`` (6, L), mass class ``k``, inputs ``u`` (6,), and row ``w`` of ``wind``
    (S, V, 6), none when ``w < 0``."""
    for c in range(CHANNELS):
        buffer[c, head] = u[c]
        t0, t1 = buffer[c, p.tap0[head, c]], buffer[c, p.tap1[head, c]]
        s0, s1, s2 = x[0, c], x[1, c], x[2, c]
        for r in range(SLOTS):
            v = p.phi[k, 0, r, c] * s0
            v += p.phi[k, 1, r, c] * s1
            v += p.phi[k, 2, r, c] * s2
            v += p.g0[k, r, c] * t0
            v += p.g1[k, r, c] * t1
            v += p.drift[k, r, c]
            if w >= 0:
                v += p.ge[k, r, c] * wind[w, i, c]
            x[r, c] = v


@numba.njit(inline="always")
def _tilt_reference(
    k: Constants, err_n: float, err_e: float, integral_n: float, integral_e: float, on: bool
) -> tuple[float, float, float, float]:
    """Horizontal velocity PI with a tilt-norm limit, integrating only while unsaturated:
    (tilt reference N, E, new integral N, E)."""
    raw_n = k.velocity_kp * err_n + integral_n
    raw_e = k.velocity_kp * err_e + integral_e
    norm = portable.jit_hypot(raw_n, raw_e)
    if norm > k.max_tilt:
        scale = k.max_tilt / norm
        return raw_n * scale, raw_e * scale, integral_n, integral_e
    if on:
        integral_n += k.velocity_gain * err_n
        integral_e += k.velocity_gain * err_e
    return raw_n, raw_e, integral_n, integral_e


@numba.njit(inline="always")
def _thrust(k: Constants, err: float, integral: float, on: bool) -> tuple[float, float]:
    """Vertical velocity PI around the nominal hover thrust, clipped to [0, max_thrust],
    integrating unless saturated with the error pushing further into the limit:
    (thrust command, new integral)."""
    raw = 1.0 + k.climb_kp * err + integral
    cmd = _clip(raw, 0.0, k.max_thrust)
    if on and (raw == cmd or (raw > cmd) == (err < 0.0)):
        integral += k.climb_gain * err
    return cmd, integral


@numba.njit(inline="always")
def _rest_on_ground(x: np.ndarray, was: bool, held_n: float, held_e: float) -> bool:
    """The ground holds the vehicle: no sinking, and no sliding or tilting while it rests
    (``held_*``: its position before the step, kept if it was resting then too). Returns
    whether it rests now."""
    if x[VERT_ALT, VERT] > 0.0:
        return False
    x[VERT_ALT, VERT] = 0.0
    if x[VERT_VEL, VERT] < 0.0:
        x[VERT_VEL, VERT] = 0.0
    if was:
        x[LAT_POS, LAT_N] = held_n
        x[LAT_POS, LAT_E] = held_e
    x[LAT_VEL, LAT_N] = 0.0
    x[LAT_VEL, LAT_E] = 0.0
    for slot in range(SLOTS):
        x[slot, TILT_N] = 0.0
        x[slot, TILT_E] = 0.0
    return True


@numba.njit(cache=True)
def _fly_vehicles(
    lo: int,
    hi: int,
    p: PlantArrays,
    loop: LoopArrays,
    ref: References,
    k: Constants,
    wind: np.ndarray,
    heads: np.ndarray,
) -> None:
    """``_fly_vehicle`` for vehicles ``lo`` to ``hi - 1``."""
    u = np.empty(CHANNELS)
    for i in range(lo, hi):
        _fly_vehicle(i, p, loop, ref, k, wind, heads, u)


@numba.njit(inline="always")
def _fly_vehicle(
    i: int,
    p: PlantArrays,
    loop: LoopArrays,
    ref: References,
    k: Constants,
    wind: np.ndarray,
    heads: np.ndarray,
    u: np.ndarray,
) -> None:
    """``len(heads)`` internal steps of vehicle ``i``; ``heads`` (S,) the input history's head
    at each step, ``wind`` (S or 1 or 0, V, 6) per step, constant, or none; ``u`` (6,) scratch."""
    steps, rows = heads.shape[0], wind.shape[0]
    x, buffer, mass = p.state[i], p.buffer[i], p.mass_class[i]
    on, rests = loop.motors_on[i], loop.grounded[i]
    gate = 1.0 if on else 0.0
    v_n, v_e, climb = ref.velocity[i, 0], ref.velocity[i, 1], -ref.velocity[i, 2]
    int_n, int_e, int_climb = loop.velocity_integral[i, 0], loop.velocity_integral[i, 1], loop.climb_integral[i]
    for s in range(steps):
        tilt_n, tilt_e, int_n, int_e = _tilt_reference(
            k, v_n - x[LAT_VEL, LAT_N], v_e - x[LAT_VEL, LAT_E], int_n, int_e, on
        )
        thrust, int_climb = _thrust(k, climb - x[VERT_VEL, VERT], int_climb, on)
        if ref.use_rate[i]:
            yaw_rate = ref.yaw_rate[i]
        else:
            yaw_rate = _clip(k.yaw_gain * (ref.yaw_target[i] - x[YAW_ANGLE, YAW]), -k.max_yaw_rate, k.max_yaw_rate)
        u[TILT_N] = (k.tilt_kp * (tilt_n - x[TILT_ANGLE, TILT_N]) - k.tilt_kd * x[TILT_RATE, TILT_N]) * gate
        u[TILT_E] = (k.tilt_kp * (tilt_e - x[TILT_ANGLE, TILT_E]) - k.tilt_kd * x[TILT_RATE, TILT_E]) * gate
        u[LAT_N], u[LAT_E] = x[TILT_ANGLE, TILT_N], x[TILT_ANGLE, TILT_E]
        u[VERT], u[YAW] = thrust * gate, yaw_rate
        loop.lateral_before[i, 0], loop.lateral_before[i, 1] = x[LAT_VEL, LAT_N], x[LAT_VEL, LAT_E]
        loop.climb_before[i] = x[VERT_VEL, VERT]
        held_n, held_e = x[LAT_POS, LAT_N], x[LAT_POS, LAT_E]
        _plant_vehicle(x, buffer, p, mass, u, heads[s], wind, i, min(s, rows - 1))
        rests = _rest_on_ground(x, rests, held_n, held_e)
        if rests:
            int_n = int_e = 0.0
    loop.velocity_integral[i, 0], loop.velocity_integral[i, 1], loop.climb_integral[i] = int_n, int_e, int_climb
    loop.grounded[i] = rests


# Two drivers under their own names (numba's cache tells functions apart by name only). The
# parallel one hands out spans of vehicles to a function of its own, not inlined: inlined into
# the parallel loop, its results differed from the serial loop's (numba's parallel transforms
# of the loop body), and a call per span costs less than a call per vehicle.
@numba.njit(cache=True)
def _closed_loop_serial(
    p: PlantArrays, loop: LoopArrays, ref: References, k: Constants, wind: np.ndarray, heads: np.ndarray
) -> None:
    _fly_vehicles(0, p.state.shape[0], p, loop, ref, k, wind, heads)


@numba.njit(cache=True, parallel=True)
def _closed_loop_parallel(
    p: PlantArrays, loop: LoopArrays, ref: References, k: Constants, wind: np.ndarray, heads: np.ndarray
) -> None:
    v = p.state.shape[0]
    spans = min(v, SPANS)
    for j in numba.prange(spans):
        _fly_vehicles(j * v // spans, (j + 1) * v // spans, p, loop, ref, k, wind, heads)


@numba.njit(cache=True)
def _open_loop(p: PlantArrays, u: np.ndarray, wind: np.ndarray, head: int) -> None:
    """One step of every vehicle's plant with inputs ``u`` (V, 6); ``wind`` (1 or 0, V, 6)."""
    for i in range(p.state.shape[0]):
        _plant_vehicle(p.state[i], p.buffer[i], p, p.mass_class[i], u[i], head, wind, i, wind.shape[0] - 1)


@numba.njit(cache=True)
def _open_loop_grounded(p: PlantArrays, loop: LoopArrays, u: np.ndarray, wind: np.ndarray, head: int) -> None:
    """``_open_loop`` with the ground's contact after the step, as ``_fly_vehicle`` has it."""
    for i in range(p.state.shape[0]):
        x = p.state[i]
        loop.lateral_before[i, 0], loop.lateral_before[i, 1] = x[LAT_VEL, LAT_N], x[LAT_VEL, LAT_E]
        loop.climb_before[i] = x[VERT_VEL, VERT]
        held_n, held_e = x[LAT_POS, LAT_N], x[LAT_POS, LAT_E]
        _plant_vehicle(x, p.buffer[i], p, p.mass_class[i], u[i], head, wind, i, wind.shape[0] - 1)
        loop.grounded[i] = _rest_on_ground(x, loop.grounded[i], held_n, held_e)


@numba.njit(cache=True)
def _motion(state: np.ndarray, position: np.ndarray, velocity: np.ndarray) -> None:
    for i in range(state.shape[0]):
        x = state[i]
        position[i, 0], position[i, 1], position[i, 2] = x[LAT_POS, LAT_N], x[LAT_POS, LAT_E], -x[VERT_ALT, VERT]
        velocity[i, 0], velocity[i, 1], velocity[i, 2] = x[LAT_VEL, LAT_N], x[LAT_VEL, LAT_E], -x[VERT_VEL, VERT]


def motion(state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(V, 3) NED positions and (V, 3) velocities of the plant states (V, 3, 6), in one pass
    (the same numbers as gathering each with numpy, in a fifth of the time at 24,576 vehicles)."""
    position, velocity = np.empty((state.shape[0], 3)), np.empty((state.shape[0], 3))
    _motion(state, position, velocity)
    return position, velocity


def closed_loop(
    p: PlantArrays, loop: LoopArrays, ref: References, k: Constants, wind: np.ndarray, heads: np.ndarray
) -> None:
    """Step every vehicle ``len(heads)`` internal steps under its controllers, in place."""
    parallel = p.state.shape[0] * heads.shape[0] >= PARALLEL_FROM
    (_closed_loop_parallel if parallel else _closed_loop_serial)(p, loop, ref, k, wind, heads)


def open_loop(p: PlantArrays, u: np.ndarray, wind: np.ndarray, head: int) -> None:
    """Step every vehicle's plant once with the inputs ``u`` (V, 6), in place."""
    _open_loop(p, u, wind, head)


def open_loop_grounded(p: PlantArrays, loop: LoopArrays, u: np.ndarray, wind: np.ndarray, head: int) -> None:
    """Step every vehicle's plant once with the inputs ``u`` (V, 6), then the ground, in place:
    the model under a controller of its own (an autopilot's motor outputs)."""
    _open_loop_grounded(p, loop, u, wind, head)
