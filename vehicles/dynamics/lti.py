"""Exact zero-order-hold discretization of linear channels with an input delay.

A channel is ``x' = A x + b u(t - tau) + E e(t)``: ``u`` is the delayed input (an actuator
command or a tilt angle), ``e`` holds undelayed exogenous inputs (gravity, wind). Both are held
constant over one step of length ``h`` (zero-order hold), which is what a digital autopilot
produces, so the discrete model equals the continuous one at the sample instants.

For a delay ``tau = (d - 1) h + tau'`` with ``0 < tau' <= h`` (Astrom & Wittenmark, *Computer-
Controlled Systems*, sec. 2.3):

    x[k+1] = Phi x[k] + g0 u[k-d+1] + g1 u[k-d] + Ge e[k]

    Phi = e^{A h},  g0 = int_0^{h-tau'} e^{A s} ds b,  g1 = e^{A (h-tau')} int_0^{tau'} e^{A s} ds b

so a delay that is not a multiple of ``h`` is still exact. ``DelayLine`` is the ring buffer that
holds the ``d + 1`` most recent inputs.

The matrix exponentials are computed here, in plain floats in a fixed order (``expm``), not by
``scipy.linalg.expm``: that one multiplies through BLAS, whose summation order depends on the CPU,
and every later step of every vehicle would inherit the last bits of its matrices.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

FloatArray = np.ndarray

TAYLOR_TERMS = 18
"""Terms of the series once the matrix is scaled to a norm <= 1/2: the next is < 2e-23."""


def _matmul(a: list[list[float]], b: list[list[float]]) -> list[list[float]]:
    """``a @ b``, each entry summed over the inner index in ascending order."""
    out = []
    for row in a:
        out_row = []
        for j in range(len(b[0])):
            acc = 0.0
            for k, v in enumerate(row):
                acc += v * b[k][j]
            out_row.append(acc)
        out.append(out_row)
    return out


def expm(m: FloatArray) -> FloatArray:
    """``e^M`` of one square matrix, by scaling and squaring a Taylor series: M / 2^s with
    ``||M / 2^s||_inf <= 1/2``, ``TAYLOR_TERMS`` terms, then ``s`` squarings. Only correctly
    rounded operations in a fixed order, so the same bits on every CPU."""
    rows = [[float(v) for v in row] for row in np.asarray(m, dtype=np.float64)]
    n = len(rows)
    norm = 0.0
    for row in rows:
        line = 0.0
        for v in row:
            line += abs(v)
        norm = max(norm, line)
    squarings = max(0, math.frexp(norm)[1] + 1) if norm > 0.5 else 0
    scaled = [[math.ldexp(v, -squarings) for v in row] for row in rows]
    result = [[1.0 if i == j else 0.0 for j in range(n)] for i in range(n)]
    term = [r[:] for r in result]
    for k in range(1, TAYLOR_TERMS + 1):
        term = [[v / k for v in row] for row in _matmul(term, scaled)]
        result = [[r + t for r, t in zip(rr, tr)] for rr, tr in zip(result, term)]
    for _ in range(squarings):
        result = _matmul(result, result)
    return np.array(result)


def _expm_with_integral(a: FloatArray, b: FloatArray, t: float) -> tuple[FloatArray, FloatArray]:
    """Return ``(e^{A t}, int_0^t e^{A s} ds B)`` for stacked ``a`` (..., n, n), ``b`` (..., n, m)."""
    n, m = a.shape[-1], b.shape[-1]
    batch = a.shape[:-2]
    aug = np.zeros(batch + (n + m, n + m))
    aug[..., :n, :n] = a * t
    aug[..., :n, n:] = b * t
    full = np.empty_like(aug)
    for index in np.ndindex(*batch):
        full[index] = expm(aug[index])
    return full[..., :n, :n], full[..., :n, n:]


@dataclass(frozen=True)
class DelaySplit:
    """A delay ``tau`` written as ``(steps - 1) * h + frac`` with ``0 < frac <= h``."""

    steps: int
    frac: float

    @classmethod
    def of(cls, tau: float, h: float) -> DelaySplit:
        if tau < 0 or h <= 0:
            raise ValueError(f"need tau >= 0 and h > 0, got tau={tau}, h={h}")
        # A tolerance keeps tau = 2h from becoming ceil(2.0000000001) = 3 steps.
        steps = max(0, math.ceil(tau / h - 1e-9))
        return cls(steps=steps, frac=tau - (steps - 1) * h)


@dataclass(frozen=True)
class Discretized:
    """Discrete matrices of one channel; leading axes (if any) are a batch of parameter sets.

    Shapes: ``phi`` (..., n, n); ``g0``, ``g1`` (..., n); ``ge`` (..., n, n_exo).
    """

    phi: FloatArray
    g0: FloatArray
    g1: FloatArray
    ge: FloatArray
    delay: DelaySplit


def discretize(a: FloatArray, b: FloatArray, e: FloatArray, tau: float, h: float) -> Discretized:
    """Discretize ``x' = A x + b u(t - tau) + E e`` exactly under zero-order hold.

    Args:
        a: (..., n, n) continuous state matrix.
        b: (..., n) input vector of the delayed input.
        e: (..., n, n_exo) matrix of the undelayed exogenous inputs.
        tau: input delay in seconds (shared by the whole batch).
        h: step in seconds.
    """
    split = DelaySplit.of(tau, h)
    b_col = b[..., None]
    phi, ge = _expm_with_integral(a, e, h)
    phi_head, int_head = _expm_with_integral(a, b_col, h - split.frac)
    _, int_tail = _expm_with_integral(a, b_col, split.frac)
    g0 = int_head[..., 0]
    g1 = np.empty_like(g0)
    for index in np.ndindex(*g0.shape[:-1]):
        g1[index] = np.array(_matmul(phi_head[index].tolist(), int_tail[index].tolist()))[:, 0]
    return Discretized(phi=phi, g0=g0, g1=g1, ge=ge, delay=split)


class DelayLine:
    """Ring buffer of the inputs of channels with their own delays: (*batch, channels, length).

    ``push(u)`` stores ``u[k]`` (*batch, channels) and returns, per channel, the two taps the
    exact discretization needs, ``(u[k-d+1], u[k-d])`` for that channel's ``d`` (``u[k]`` for
    both when ``d = 0``, whose ``g0`` is zero). Before the first push the buffer holds zeros.
    """

    def __init__(self, batch: tuple[int, ...], steps: list[int]) -> None:
        length = max(steps) + 1
        channels = len(steps)
        self.length = length
        self.buffer = np.zeros(batch + (channels, length))
        steps_arr = np.asarray(steps)
        lag0 = np.maximum(steps_arr - 1, 0)
        heads = np.arange(length)[:, None]
        self.tap_tables = tuple(np.ascontiguousarray((heads - lag) % length) for lag in (lag0, steps_arr))
        """(length, channels) each: where the two taps of every channel are when the head is at
        a position (``vehicles.dynamics.kernel`` reads the buffer through these)."""
        self._head = 0

    def advance(self, steps: int) -> np.ndarray:
        """Move the head ``steps`` places; returns the head of each step, (steps,), for the
        caller to store that step's inputs at."""
        heads = (self._head + 1 + np.arange(steps)) % self.length
        self._head = int(heads[-1])
        return heads

    def push(self, u: FloatArray) -> tuple[FloatArray, FloatArray]:
        head = int(self.advance(1)[0])
        self.buffer[..., head] = u
        channels = np.arange(self.buffer.shape[-2])
        return (
            self.buffer[..., channels, self.tap_tables[0][head]],
            self.buffer[..., channels, self.tap_tables[1][head]],
        )

    def fill(self, channel: int, value: FloatArray | float, mask: FloatArray | None = None) -> None:
        """Set one channel's whole history to ``value`` (all vehicles, or where ``mask``)."""
        v = np.asarray(value, dtype=np.float64)
        if mask is None:
            self.buffer[..., channel, :] = v[..., None] if v.ndim else v
        else:
            self.buffer[mask, channel, :] = v[..., None] if v.ndim else v

    def history(self, channel: int) -> FloatArray:
        """A copy of one channel's stored inputs, oldest first: (*batch, length)."""
        return np.roll(self.buffer[..., channel, :], -(self._head + 1), axis=-1)
