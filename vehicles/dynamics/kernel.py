"""The model's internal steps, compiled with numba: the one implementation of stepping.

``Multirotor.step`` (controllers, plant, ground) and ``Plant.step`` (the open-loop plant) call
these with their arrays flat over the batch: V = prod(batch) vehicles, the first axis of every
array. Each vehicle is stepped on its own, in the same order of floating-point operations
whatever the batch (no BLAS, no reassociation, no fused multiply-add: numba's default IEEE
arithmetic), so a batch of one and a batch of many agree bit for bit. Large batches run on every
core, small ones in the calling thread (starting the thread pool costs more than a vehicle
process's whole step).

Vehicles are stepped in blocks of up to ``LANES`` of one mass class, side by side: the block's
scratch holds each quantity of its vehicles in a row (``_at``), and every phase of a step
(controllers, plant, wind, ground) is one loop over the lanes, which LLVM compiles to SIMD
instructions. A SIMD lane does what a scalar operation does, IEEE-rounded the same, so the bits
do not depend on the vector width; for that the loops have no branches (both sides of a choice
are computed and one is selected) and read every operand into a local first.

Layouts (``vehicles.dynamics.plant``): ``state`` (V, 3 slots, 6 channels); the discrete matrices per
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
from vehicles.dynamics.channels import SLOTS, Ch, Lateral, Tilt, Vertical, Yaw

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
LANES = 64
"""Vehicles of one block: enough to amortize a loop's set-up, few enough that the block's
scratch stays in the first-level cache."""

# Rows of a block's scratch, each LANES wide: the plant's state (slot * 6 + channel), its inputs,
# the wind, then what the controllers and the ground use and keep.
ROW_STATE = 0
ROW_U = ROW_STATE + SLOTS * CHANNELS
ROW_WIND = ROW_U + CHANNELS
(
    ROW_V_N,
    ROW_V_E,
    ROW_CLIMB,
    ROW_YAW_TARGET,
    ROW_YAW_RATE,
    ROW_USE_RATE,
    ROW_GATE,
    ROW_INT_N,
    ROW_INT_E,
    ROW_INT_CLIMB,
    ROW_RESTS,
    ROW_HELD_N,
    ROW_HELD_E,
    ROW_LAT_BEFORE_N,
    ROW_LAT_BEFORE_E,
    ROW_CLIMB_BEFORE,
    ROWS,
) = range(ROW_WIND + CHANNELS, ROW_WIND + CHANNELS + 17)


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


class Coefficients(NamedTuple):
    """One row of one channel's update at one mass: ``next = from0 * s0 + from1 * s1 + from2 *
    s2 + tap0 * u0 + tap1 * u1 + drift`` (in that order; ``_wind`` then adds ``ge * w`` where
    there is wind)."""

    from0: float
    from1: float
    from2: float
    tap0: float
    tap1: float
    drift: float


# ------------------------------------------------------------------------------ the block's rows
@numba.njit(inline="always")
def _at(row: int, lane: int) -> int:
    """Index of ``lane`` of ``row`` in a block's scratch (ROWS * LANES) or input history."""
    return row * LANES + lane


@numba.njit(inline="always")
def _row(block: np.ndarray, row: int) -> np.ndarray:
    """Row ``row`` of a block's scratch or input history (LANES,), a view."""
    return block[row * LANES : (row + 1) * LANES]


@numba.njit(inline="always")
def _state(slot: int, channel: int) -> int:
    """The row of the plant's state ``state[slot, channel]``."""
    return ROW_STATE + slot * CHANNELS + channel


@numba.njit(inline="always")
def _clip(value: float, lo: float, hi: float) -> float:
    """``min(max(value, lo), hi)``, NaN passing through, as selects (numba's ``min``/``max`` are
    slow here, and branches keep a loop from being vectorized)."""
    out = lo if value < lo else value
    return hi if value > hi else out


@numba.njit(cache=True)
def _block_end(mass_class: np.ndarray, a: int, hi: int) -> int:
    """End of the block from vehicle ``a``: up to LANES vehicles of its mass class, before ``hi``."""
    limit = a + LANES if a + LANES < hi else hi
    b = a + 1
    while b < limit and mass_class[b] == mass_class[a]:
        b += 1
    return b


@numba.njit(cache=True)
def _load_plant(a: int, n: int, p: PlantArrays, x: np.ndarray, history: np.ndarray) -> None:
    """Vehicles ``a`` to ``a + n - 1``'s plant states and input histories into the block."""
    length = p.buffer.shape[2]
    for j in range(n):
        for slot in range(SLOTS):
            for c in range(CHANNELS):
                x[_at(_state(slot, c), j)] = p.state[a + j, slot, c]
        for c in range(CHANNELS):
            for h in range(length):
                history[_at(c * length + h, j)] = p.buffer[a + j, c, h]


@numba.njit(cache=True)
def _store_plant(a: int, n: int, p: PlantArrays, x: np.ndarray, history: np.ndarray) -> None:
    """The block's plant states and input histories back to vehicles ``a`` to ``a + n - 1``."""
    length = p.buffer.shape[2]
    for j in range(n):
        for slot in range(SLOTS):
            for c in range(CHANNELS):
                p.state[a + j, slot, c] = x[_at(_state(slot, c), j)]
        for c in range(CHANNELS):
            for h in range(length):
                p.buffer[a + j, c, h] = history[_at(c * length + h, j)]


@numba.njit(cache=True)
def _load_loop(a: int, n: int, loop: LoopArrays, x: np.ndarray) -> None:
    """Vehicles ``a`` to ``a + n - 1``'s controller and ground memory into the block."""
    for j in range(n):
        i = a + j
        x[_at(ROW_INT_N, j)], x[_at(ROW_INT_E, j)] = loop.velocity_integral[i, 0], loop.velocity_integral[i, 1]
        x[_at(ROW_INT_CLIMB, j)] = loop.climb_integral[i]
        x[_at(ROW_GATE, j)] = 1.0 if loop.motors_on[i] else 0.0
        x[_at(ROW_RESTS, j)] = 1.0 if loop.grounded[i] else 0.0


@numba.njit(cache=True)
def _store_loop(a: int, n: int, loop: LoopArrays, x: np.ndarray) -> None:
    """The block's controller and ground memory back to vehicles ``a`` to ``a + n - 1``."""
    for j in range(n):
        i = a + j
        loop.velocity_integral[i, 0], loop.velocity_integral[i, 1] = x[_at(ROW_INT_N, j)], x[_at(ROW_INT_E, j)]
        loop.climb_integral[i] = x[_at(ROW_INT_CLIMB, j)]
        loop.grounded[i] = x[_at(ROW_RESTS, j)] != 0.0
        loop.lateral_before[i, 0] = x[_at(ROW_LAT_BEFORE_N, j)]
        loop.lateral_before[i, 1] = x[_at(ROW_LAT_BEFORE_E, j)]
        loop.climb_before[i] = x[_at(ROW_CLIMB_BEFORE, j)]


@numba.njit(cache=True)
def _load_references(a: int, n: int, ref: References, x: np.ndarray) -> None:
    """Vehicles ``a`` to ``a + n - 1``'s references into the block."""
    for j in range(n):
        i = a + j
        x[_at(ROW_V_N, j)], x[_at(ROW_V_E, j)] = ref.velocity[i, 0], ref.velocity[i, 1]
        x[_at(ROW_CLIMB, j)] = -ref.velocity[i, 2]
        x[_at(ROW_YAW_TARGET, j)], x[_at(ROW_YAW_RATE, j)] = ref.yaw_target[i], ref.yaw_rate[i]
        x[_at(ROW_USE_RATE, j)] = 1.0 if ref.use_rate[i] else 0.0


@numba.njit(cache=True)
def _load_inputs(a: int, n: int, u: np.ndarray, x: np.ndarray) -> None:
    """Vehicles ``a`` to ``a + n - 1``'s plant inputs ``u`` (V, 6) into the block."""
    for j in range(n):
        for c in range(CHANNELS):
            x[_at(ROW_U + c, j)] = u[a + j, c]


# ---------------------------------------------------------------------------- one step of a block
@numba.njit(inline="always")
def _tilt_reference(
    k: Constants, err_n: float, err_e: float, integral_n: float, integral_e: float, on: bool
) -> tuple[float, float, float, float]:
    """Horizontal velocity PI with a tilt-norm limit, integrating only while unsaturated:
    (tilt reference N, E, new integral N, E)."""
    raw_n = k.velocity_kp * err_n + integral_n
    raw_e = k.velocity_kp * err_e + integral_e
    norm = portable.jit_hypot(raw_n, raw_e)
    saturated = norm > k.max_tilt
    scale = k.max_tilt / norm if saturated else 1.0  # (no division by zero where numba is off)
    grow = on & (not saturated)
    return (
        raw_n * scale if saturated else raw_n,
        raw_e * scale if saturated else raw_e,
        integral_n + k.velocity_gain * err_n if grow else integral_n,
        integral_e + k.velocity_gain * err_e if grow else integral_e,
    )


@numba.njit(inline="always")
def _thrust(k: Constants, err: float, integral: float, on: bool) -> tuple[float, float]:
    """Vertical velocity PI around the nominal hover thrust, clipped to [0, max_thrust],
    integrating unless saturated with the error pushing further into the limit:
    (thrust command, new integral)."""
    raw = 1.0 + k.climb_kp * err + integral
    cmd = _clip(raw, 0.0, k.max_thrust)
    grow = on & ((raw == cmd) | ((raw > cmd) == (err < 0.0)))
    return cmd, integral + k.climb_gain * err if grow else integral


@numba.njit(cache=True, error_model="numpy")
def _controllers(n: int, k: Constants, x: np.ndarray) -> None:
    """The controllers: the plant's inputs (rows ``ROW_U``) from the state and references, and
    their integrals, for each lane. (``error_model="numpy"``: a division by zero whose result is
    not selected need not be checked.)"""
    for j in range(n):
        gate = x[_at(ROW_GATE, j)]
        on = gate != 0.0
        err_n = x[_at(ROW_V_N, j)] - x[_at(_state(LAT_VEL, LAT_N), j)]
        err_e = x[_at(ROW_V_E, j)] - x[_at(_state(LAT_VEL, LAT_E), j)]
        tilt_n, tilt_e, x[_at(ROW_INT_N, j)], x[_at(ROW_INT_E, j)] = _tilt_reference(
            k, err_n, err_e, x[_at(ROW_INT_N, j)], x[_at(ROW_INT_E, j)], on
        )
        err = x[_at(ROW_CLIMB, j)] - x[_at(_state(VERT_VEL, VERT), j)]
        thrust, x[_at(ROW_INT_CLIMB, j)] = _thrust(k, err, x[_at(ROW_INT_CLIMB, j)], on)
        turn = _clip(
            k.yaw_gain * (x[_at(ROW_YAW_TARGET, j)] - x[_at(_state(YAW_ANGLE, YAW), j)]),
            -k.max_yaw_rate,
            k.max_yaw_rate,
        )
        rate = x[_at(ROW_YAW_RATE, j)]
        angle_n, angle_e = x[_at(_state(TILT_ANGLE, TILT_N), j)], x[_at(_state(TILT_ANGLE, TILT_E), j)]
        rate_n, rate_e = x[_at(_state(TILT_RATE, TILT_N), j)], x[_at(_state(TILT_RATE, TILT_E), j)]
        x[_at(ROW_U + TILT_N, j)] = (k.tilt_kp * (tilt_n - angle_n) - k.tilt_kd * rate_n) * gate
        x[_at(ROW_U + TILT_E, j)] = (k.tilt_kp * (tilt_e - angle_e) - k.tilt_kd * rate_e) * gate
        x[_at(ROW_U + LAT_N, j)], x[_at(ROW_U + LAT_E, j)] = angle_n, angle_e
        x[_at(ROW_U + VERT, j)] = thrust * gate
        x[_at(ROW_U + YAW, j)] = rate if x[_at(ROW_USE_RATE, j)] != 0.0 else turn


@numba.njit(cache=True)
def _remember(n: int, x: np.ndarray) -> None:
    """Keep the velocities before the step (``LoopArrays.lateral_before``, ``climb_before``) and
    the position the ground holds a resting vehicle at."""
    for j in range(n):
        x[_at(ROW_LAT_BEFORE_N, j)] = x[_at(_state(LAT_VEL, LAT_N), j)]
        x[_at(ROW_LAT_BEFORE_E, j)] = x[_at(_state(LAT_VEL, LAT_E), j)]
        x[_at(ROW_CLIMB_BEFORE, j)] = x[_at(_state(VERT_VEL, VERT), j)]
        x[_at(ROW_HELD_N, j)] = x[_at(_state(LAT_POS, LAT_N), j)]
        x[_at(ROW_HELD_E, j)] = x[_at(_state(LAT_POS, LAT_E), j)]


@numba.njit(inline="always")
def _coefficients(p: PlantArrays, m: int, r: int, c: int) -> Coefficients:
    """Row ``r`` of channel ``c``'s update at mass class ``m``."""
    phi = p.phi
    return Coefficients(
        phi[m, 0, r, c], phi[m, 1, r, c], phi[m, 2, r, c], p.g0[m, r, c], p.g1[m, r, c], p.drift[m, r, c]
    )


@numba.njit(inline="always")
def _next(q: Coefficients, s0: float, s1: float, s2: float, u0: float, u1: float) -> float:
    v = q.from0 * s0
    v += q.from1 * s1
    v += q.from2 * s2
    v += q.tap0 * u0
    v += q.tap1 * u1
    v += q.drift
    return v


@numba.njit(cache=True)
def _plant(n: int, p: PlantArrays, m: int, head: int, x: np.ndarray, history: np.ndarray) -> None:
    """One step of the block's plant (mass class ``m``), in place: the inputs (rows ``ROW_U``)
    go into the input history at ``head``, and each channel's three slots are updated from its
    slots and its two delayed inputs."""
    length = p.buffer.shape[2]
    for c in range(CHANNELS):
        newest, u = _row(history, c * length + head), _row(x, ROW_U + c)
        for j in range(n):
            newest[j] = u[j]
        t0, t1 = _row(history, c * length + p.tap0[head, c]), _row(history, c * length + p.tap1[head, c])
        x0, x1, x2 = _row(x, _state(0, c)), _row(x, _state(1, c)), _row(x, _state(2, c))
        q0, q1, q2 = _coefficients(p, m, 0, c), _coefficients(p, m, 1, c), _coefficients(p, m, 2, c)
        for j in range(n):
            s0, s1, s2, u0, u1 = x0[j], x1[j], x2[j], t0[j], t1[j]
            x0[j] = _next(q0, s0, s1, s2, u0, u1)
            x1[j] = _next(q1, s0, s1, s2, u0, u1)
            x2[j] = _next(q2, s0, s1, s2, u0, u1)


@numba.njit(cache=True)
def _wind(a: int, n: int, p: PlantArrays, m: int, wind: np.ndarray, w: int, x: np.ndarray) -> None:
    """Add row ``w`` of ``wind`` (S, V, 6), the exogenous input, to the block's new state."""
    for c in range(CHANNELS):
        air = _row(x, ROW_WIND + c)
        for j in range(n):
            air[j] = wind[w, a + j, c]
        for r in range(SLOTS):
            e, out = p.ge[m, r, c], _row(x, _state(r, c))
            for j in range(n):
                out[j] += e * air[j]


@numba.njit(cache=True)
def _ground(n: int, x: np.ndarray) -> None:
    """The ground holds each vehicle at or below zero altitude: no sinking, and no sliding or
    tilting while it rests (at the position before the step, if it was resting then too)."""
    for j in range(n):
        alt, climb = x[_at(_state(VERT_ALT, VERT), j)], x[_at(_state(VERT_VEL, VERT), j)]
        rests = not (alt > 0.0)
        hold = rests & (x[_at(ROW_RESTS, j)] != 0.0)
        held_n, held_e = x[_at(ROW_HELD_N, j)], x[_at(ROW_HELD_E, j)]
        pos_n, pos_e = x[_at(_state(LAT_POS, LAT_N), j)], x[_at(_state(LAT_POS, LAT_E), j)]
        x[_at(_state(VERT_ALT, VERT), j)] = 0.0 if rests else alt
        x[_at(_state(VERT_VEL, VERT), j)] = 0.0 if rests & (climb < 0.0) else climb
        x[_at(_state(LAT_POS, LAT_N), j)] = held_n if hold else pos_n
        x[_at(_state(LAT_POS, LAT_E), j)] = held_e if hold else pos_e
        for row in (_state(LAT_VEL, LAT_N), _state(LAT_VEL, LAT_E)):
            value = x[_at(row, j)]
            x[_at(row, j)] = 0.0 if rests else value
        for slot in range(SLOTS):
            for c in (TILT_N, TILT_E):
                value = x[_at(_state(slot, c), j)]
                x[_at(_state(slot, c), j)] = 0.0 if rests else value
        x[_at(ROW_RESTS, j)] = 1.0 if rests else 0.0


@numba.njit(cache=True)
def _rest_integrals(n: int, x: np.ndarray) -> None:
    """Clear the horizontal velocity integrals of the vehicles resting on the ground."""
    for j in range(n):
        rests = x[_at(ROW_RESTS, j)] != 0.0
        for row in (ROW_INT_N, ROW_INT_E):
            value = x[_at(row, j)]
            x[_at(row, j)] = 0.0 if rests else value


@numba.njit(inline="always")
def _after_inputs(
    a: int, n: int, p: PlantArrays, m: int, head: int, wind: np.ndarray, w: int, x: np.ndarray, history: np.ndarray
) -> None:
    """A step once the plant's inputs are in the block: the plant, the wind (row ``w``, none
    when ``w < 0``) and the ground."""
    _remember(n, x)
    _plant(n, p, m, head, x, history)
    if w >= 0:
        _wind(a, n, p, m, wind, w, x)
    _ground(n, x)


# -------------------------------------------------------------------------------------- drivers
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
    """``len(heads)`` internal steps of vehicles ``lo`` to ``hi - 1`` under their controllers,
    block by block; ``heads`` (S,) the input history's head at each step, ``wind`` (S or 1 or 0,
    V, 6) per step, constant, or none."""
    x, history = np.empty(ROWS * LANES), np.empty(CHANNELS * p.buffer.shape[2] * LANES)
    rows, a = wind.shape[0], lo
    while a < hi:
        b = _block_end(p.mass_class, a, hi)
        _load_plant(a, b - a, p, x, history)
        _load_loop(a, b - a, loop, x)
        _load_references(a, b - a, ref, x)
        for s in range(heads.shape[0]):
            _controllers(b - a, k, x)
            _after_inputs(a, b - a, p, p.mass_class[a], heads[s], wind, s if s < rows else rows - 1, x, history)
            _rest_integrals(b - a, x)
        _store_plant(a, b - a, p, x, history)
        _store_loop(a, b - a, loop, x)
        a = b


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
    x, history = np.empty(ROWS * LANES), np.empty(CHANNELS * p.buffer.shape[2] * LANES)
    a = 0
    while a < p.state.shape[0]:
        b = _block_end(p.mass_class, a, p.state.shape[0])
        _load_plant(a, b - a, p, x, history)
        _load_inputs(a, b - a, u, x)
        _plant(b - a, p, p.mass_class[a], head, x, history)
        if wind.shape[0] > 0:
            _wind(a, b - a, p, p.mass_class[a], wind, 0, x)
        _store_plant(a, b - a, p, x, history)
        a = b


@numba.njit(cache=True)
def _open_loop_grounded(p: PlantArrays, loop: LoopArrays, u: np.ndarray, wind: np.ndarray, head: int) -> None:
    """``_open_loop`` with the ground's contact after the step, as the closed loop has it."""
    x, history = np.empty(ROWS * LANES), np.empty(CHANNELS * p.buffer.shape[2] * LANES)
    a = 0
    while a < p.state.shape[0]:
        b = _block_end(p.mass_class, a, p.state.shape[0])
        _load_plant(a, b - a, p, x, history)
        _load_loop(a, b - a, loop, x)
        _load_inputs(a, b - a, u, x)
        _after_inputs(a, b - a, p, p.mass_class[a], head, wind, wind.shape[0] - 1, x, history)
        _store_plant(a, b - a, p, x, history)
        _store_loop(a, b - a, loop, x)
        a = b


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
