"""The actor's decision has the same bits on every CPU: ``agents.policies.mlp`` equals, bit for bit, a
plain-Python scalar reference that rounds to float32 after every product and every sum, in the
order the module documents. Nothing here depends on this machine's BLAS or SIMD level."""

from __future__ import annotations

import struct
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from agents.policies import mlp, path
from agents.policies.policy import ActorPolicy
from contracts import portable

Spec = dict[str, Any]
Arrays = dict[str, np.ndarray]


def navigation() -> Path:
    """The bundled navigation policy's file."""
    found = path("bundled:navigation")
    assert found is not None
    return found


def f32(v: float) -> float:
    """Round a double to the nearest float32 (products of two float32 are exact in a double, and a
    double-rounded float32 sum equals the directly rounded one: 53 >= 2 * 24 + 2)."""
    return struct.unpack("f", struct.pack("f", v))[0]


def reference(x: list[float], weights: list[np.ndarray], biases: list[np.ndarray]) -> list[float]:
    """One row through the network, one scalar at a time."""
    cur = [f32(v) for v in x]
    for layer, (w, b) in enumerate(zip(weights, biases)):
        w_rows, b_list = w.tolist(), b.tolist()
        nxt = []
        for j in range(len(b_list)):
            s = 0.0
            for k, xk in enumerate(cur):
                s = f32(s + f32(xk * w_rows[k][j]))
            s = f32(s + b_list[j])
            nxt.append(s if layer == len(weights) - 1 or s >= 0.0 else 0.0)
        cur = nxt
    return [portable.REFERENCE["tanh"](v) for v in cur]


def _network(rng: np.random.Generator, sizes: list[int]) -> tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...]]:
    weights = tuple((rng.normal(size=(a, b)) / np.sqrt(a)).astype(np.float32) for a, b in zip(sizes[:-1], sizes[1:]))
    biases = tuple(rng.normal(scale=0.3, size=b).astype(np.float32) for b in sizes[1:])
    return weights, biases


def _check(x: np.ndarray, weights: tuple[np.ndarray, ...], biases: tuple[np.ndarray, ...]) -> None:
    got = mlp.forward(x, weights, biases)
    want = np.array([reference(row.tolist(), list(weights), list(biases)) for row in x.astype(np.float32)])
    assert got.dtype == np.float64
    assert np.array_equal(got.view(np.int64), want.view(np.int64)), np.abs(got - want).max()


@pytest.mark.parametrize("rows", [1, 3, 4, 5, 9, 50])
def test_random_networks_equal_the_scalar_reference(rows: int) -> None:
    rng = np.random.default_rng(rows)
    for sizes in ([19, 64, 64, 64, 64, 2], [7, 5, 2], [3, 2]):
        weights, biases = _network(rng, sizes)
        x = rng.normal(scale=2.0, size=(rows, sizes[0]))
        x[:, ::3] = 0.0  # zero inputs take the skip in the one-row path
        _check(x, weights, biases)


def test_the_bundled_policy_equals_the_scalar_reference() -> None:
    actor = ActorPolicy(navigation(), 4.0)
    rng = np.random.default_rng(11)
    x = np.concatenate(
        [rng.uniform(-1, 1, size=(37, actor.weights[0].shape[0])), np.zeros((1, actor.weights[0].shape[0]))]
    )
    _check(x, actor.weights, actor.biases)
    assert np.array_equal(actor.forward(x), mlp.forward(x, actor.weights, actor.biases))


def test_a_row_has_the_same_bits_alone_or_in_any_batch() -> None:
    weights, biases = _network(np.random.default_rng(0), [19, 64, 64, 2])
    x = np.random.default_rng(1).normal(size=(13, 19))
    batch = mlp.forward(x, weights, biases)
    for i in range(13):
        assert np.array_equal(mlp.forward(x[i : i + 1], weights, biases), batch[i : i + 1])
    assert np.array_equal(mlp.forward(x[5:12], weights, biases), batch[5:12])


def test_the_actor_stays_close_to_numpy() -> None:
    """Another order of summation changes the last bits only."""
    weights, biases = _network(np.random.default_rng(4), [19, 64, 64, 64, 64, 2])
    x = np.random.default_rng(5).normal(size=(50, 19)).astype(np.float32)
    h = x
    for w, b in zip(weights[:-1], biases[:-1]):
        h = np.maximum(h @ w + b, 0.0)
    assert np.allclose(mlp.forward(x, weights, biases), np.tanh(h @ weights[-1] + biases[-1]), atol=2e-6)


def _rewrite(tmp_path: Path, change: Callable[[Spec, Arrays], None]) -> str:
    import json

    with np.load(navigation()) as f:
        arrays = {k: f[k] for k in f.files}
    spec = json.loads(str(arrays["spec"]))
    change(spec, arrays)
    arrays["spec"] = np.array(json.dumps(spec))
    out = tmp_path / "changed.npz"
    np.savez(out, **arrays)
    return str(out)


def test_a_policy_trained_on_another_observation_is_refused_naming_the_difference(tmp_path: Path) -> None:
    from contracts.errors import ConfigError

    def swap(spec: Spec, _: Arrays) -> None:
        layout = spec["observation"]["layout"]
        layout[7], layout[8] = layout[8], layout[7]

    with pytest.raises(ConfigError, match="differs from the code's at column 7.*another order"):
        ActorPolicy(_rewrite(tmp_path, swap), 4.0)

    def rename(spec: Spec, _: Arrays) -> None:
        spec["observation"]["layout"][2] = "target_close_n"

    with pytest.raises(ConfigError, match=r"missing \['target_near_n'\], unknown \['target_close_n'\]"):
        ActorPolicy(_rewrite(tmp_path, rename), 4.0)

    def near(spec: Spec, _: Arrays) -> None:
        spec["observation"]["near_m"] = 5.0

    with pytest.raises(ConfigError, match="near_m = 5.0, the code builds 10.0"):
        ActorPolicy(_rewrite(tmp_path, near), 4.0)

    def shapes(_: Spec, arrays: Arrays) -> None:
        arrays["w0"] = arrays["w0"][:-1]

    with pytest.raises(ConfigError, match="layer 0 has weights"):
        ActorPolicy(_rewrite(tmp_path, shapes), 4.0)

    def nan(_: Spec, arrays: Arrays) -> None:

        arrays["b2"] = np.full_like(arrays["b2"], np.nan)

    with pytest.raises(ConfigError, match="layer 2 holds NaN"):
        ActorPolicy(_rewrite(tmp_path, nan), 4.0)
