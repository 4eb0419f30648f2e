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
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

FloatArray = np.ndarray


def _expm_with_integral(a: FloatArray, b: FloatArray, t: float) -> tuple[FloatArray, FloatArray]:
    """Return ``(e^{A t}, int_0^t e^{A s} ds B)`` for stacked ``a`` (..., n, n), ``b`` (..., n, m)."""
    n, m = a.shape[-1], b.shape[-1]
    batch = a.shape[:-2]
    aug = np.zeros(batch + (n + m, n + m))
    aug[..., :n, :n] = a * t
    aug[..., :n, n:] = b * t
    full = expm(aug)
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
    g1 = (phi_head @ int_tail)[..., 0]
    return Discretized(phi=phi, g0=g0, g1=g1, ge=ge, delay=split)


class DelayLine:
    """Ring buffer of the last ``steps + 1`` inputs of a batch of delayed channels.

    ``push(u)`` stores ``u[k]`` and returns ``(u[k-d+1], u[k-d])``, the two taps that the exact
    discretization needs. Before the first push the buffer holds ``initial``.
    """

    def __init__(self, shape: tuple[int, ...], steps: int, initial: float = 0.0) -> None:
        self._length = steps + 1
        self._steps = steps
        self._buffer = np.full((self._length,) + shape, initial, dtype=np.float64)
        self._head = 0

    def push(self, u: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Store ``u`` (shape ``shape``) as the newest input and return the two delayed taps."""
        self._head = (self._head + 1) % self._length
        self._buffer[self._head] = u
        # With steps = 0, tap0 would be u[k+1]; its coefficient g0 is zero then, use u[k].
        lag0 = max(self._steps - 1, 0)
        tap0 = self._buffer[(self._head - lag0) % self._length]
        tap1 = self._buffer[(self._head - self._steps) % self._length]
        return tap0, tap1

    def fill(self, value: FloatArray | float, mask: FloatArray | None = None) -> None:
        """Set the whole history to ``value`` (all of it, or where ``mask`` is true)."""
        if mask is None:
            self._buffer[...] = value
        else:
            self._buffer[:, mask] = value

    @property
    def history(self) -> FloatArray:
        """A copy of the stored inputs, oldest first: (steps + 1, *shape)."""
        return np.roll(self._buffer, -(self._head + 1), axis=0).copy()
