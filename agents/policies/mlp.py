"""The exported actor's forward pass: a compiled multilayer perceptron with a fixed order of
floating-point operations, so that a decision has the same bits on every x86-64 CPU.

numpy's ``x @ w`` goes through OpenBLAS, whose kernel, and with it the order in which a dot
product is summed, depends on the CPU; numpy's ``tanh`` runs an AVX-512 kernel where the CPU
has one. Here the order is written down and compiled without ``fastmath`` (LLVM may vectorize
across outputs but neither reorder a sum nor fuse a multiply-add):

- each layer's output ``j`` is, in float32, ``s = 0; for k = 0, 1, ...: s = s + x[k] * w[k, j]``
  (each product and each sum rounded to float32), then ``s = s + b[j]``; every layer but the
  last then takes ``max(s, 0)`` (ReLU);
- the last layer's outputs are widened to float64 and go through ``contracts.portable.tanh``.

Rows are taken four at a time (one load of a weight serves four rows) and the rest one by one;
both give exactly the order above, which ``tests/test_actor_bits.py`` checks against a plain-
Python scalar reference.
"""

from __future__ import annotations

import numba
import numpy as np

from contracts import portable

ROWS = 4
"""Rows a block of the batched path carries through the layers together."""


def forward(x: np.ndarray, weights: tuple[np.ndarray, ...], biases: tuple[np.ndarray, ...]) -> np.ndarray:
    """(B, D) observations -> (B, out) float64 actions in [-1, 1].

    Args:
        x: (B, D), converted to float32.
        weights: per layer (in, out) float32, C-contiguous, ``in`` of the first = D.
        biases: per layer (out,) float32.
    """
    x32 = np.ascontiguousarray(x, dtype=np.float32)
    out = np.empty((x32.shape[0], weights[-1].shape[1]))
    _forward(x32, weights, biases, out)
    return out


@numba.njit(cache=True)
def _forward(x: np.ndarray, weights: tuple[np.ndarray, ...], biases: tuple[np.ndarray, ...], out: np.ndarray) -> None:
    rows, width = x.shape
    for layer in range(len(weights)):
        width = max(width, weights[layer].shape[1])
    blocks = rows - rows % ROWS
    cur, nxt = np.zeros((ROWS, width), np.float32), np.empty((ROWS, width), np.float32)
    for start in range(0, blocks, ROWS):
        _load(x, start, ROWS, cur)
        for layer in range(len(weights)):
            _layer_block(cur, weights[layer], biases[layer], layer == len(weights) - 1, nxt)
        _emit(cur, start, ROWS, out)
    for start in range(blocks, rows):
        _load(x, start, 1, cur)
        for layer in range(len(weights)):
            _layer_row(cur[0], weights[layer], biases[layer], layer == len(weights) - 1, nxt[0])
        _emit(cur, start, 1, out)


@numba.njit(inline="always")
def _load(x: np.ndarray, start: int, count: int, cur: np.ndarray) -> None:
    for r in range(count):
        for k in range(x.shape[1]):
            cur[r, k] = x[start + r, k]


@numba.njit(inline="always")
def _emit(cur: np.ndarray, start: int, count: int, out: np.ndarray) -> None:
    for r in range(count):
        for j in range(out.shape[1]):
            out[start + r, j] = portable.jit_tanh(np.float64(cur[r, j]))


@numba.njit(inline="always")
def _finish(acc: np.ndarray, b: np.ndarray, last: bool, cur: np.ndarray) -> None:
    """Bias, then ReLU unless ``last``: ``acc`` (out,) into ``cur``."""
    for j in range(b.shape[0]):
        s = acc[j] + b[j]
        if not last and s < 0.0:
            s = np.float32(0.0)
        cur[j] = s


@numba.njit(inline="always")
def _layer_row(cur: np.ndarray, w: np.ndarray, b: np.ndarray, last: bool, acc: np.ndarray) -> None:
    """One row through one layer, in place in ``cur`` (width,); ``acc`` is scratch. A zero input
    is skipped: adding its +-0 products leaves every sum as it is."""
    n_in, n_out = w.shape
    acc[:n_out] = 0.0
    for k in range(n_in):
        xk = cur[k]
        if xk != 0.0:
            for j in range(n_out):
                acc[j] += xk * w[k, j]
    _finish(acc, b, last, cur)


@numba.njit(inline="always")
def _layer_block(cur: np.ndarray, w: np.ndarray, b: np.ndarray, last: bool, acc: np.ndarray) -> None:
    """Four rows through one layer, in place in ``cur`` (4, width); ``acc`` is scratch."""
    n_in, n_out = w.shape
    acc[:, :n_out] = 0.0
    for k in range(n_in):
        x0, x1, x2, x3 = cur[0, k], cur[1, k], cur[2, k], cur[3, k]
        for j in range(n_out):
            wkj = w[k, j]
            acc[0, j] += x0 * wkj
            acc[1, j] += x1 * wkj
            acc[2, j] += x2 * wkj
            acc[3, j] += x3 * wkj
    for r in range(ROWS):
        _finish(acc[r], b, last, cur[r])
