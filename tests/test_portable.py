"""The recorded path's math gives the same bits on every CPU: each compiled function equals its
plain-Python definition bit for bit (whatever this machine's SIMD level, libm or BLAS), and is
accurate. ``tests/test_actor_bits.py`` does the same for the actor."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest
import scipy.linalg

from contracts import portable
from vehicles.dynamics.lti import expm

RNG = np.random.default_rng(20261217)
SPECIAL = [
    0.0,
    -0.0,
    1e-300,
    -1e-300,
    5e-324,
    1e-9,
    0.5,
    1.0,
    -1.0,
    2.0,
    math.pi / 4,
    math.pi / 2,
    math.pi,
    3 * math.pi / 2,
    2 * math.pi,
    21.9,
    22.1,
    700.0,
    -700.0,
    709.9,
    -746.0,
    1e6,
    -1e6,
    math.inf,
    -math.inf,
    math.nan,
]


def _inputs(name: str) -> np.ndarray:
    wide = np.concatenate(
        [RNG.uniform(-30, 30, 4000), RNG.normal(0, 1, 2000), RNG.uniform(-1e5, 1e5, 1000), np.asarray(SPECIAL)]
    )
    return np.abs(wide) if name == "log" else wide


def _bits(a: npt.ArrayLike) -> np.ndarray:
    """NaNs of any payload compare equal; everything else by its 64 bits."""
    a = np.asarray(a, dtype=np.float64)
    return np.where(np.isnan(a), np.int64(-1), a.view(np.int64))


@pytest.mark.parametrize("name", ["sin", "cos", "exp", "expm1", "tanh", "log", "atan"])
def test_each_compiled_function_is_its_plain_python_definition(name: str) -> None:
    x = _inputs(name)
    reference = np.array([portable.REFERENCE[name](float(v)) for v in x])
    ufunc = portable.ufunc(name)
    with np.errstate(invalid="ignore"):  # sin(inf) is NaN and says so, as numpy's does
        assert np.array_equal(_bits(ufunc(x)), _bits(reference))
    assert np.array_equal(_bits([ufunc(float(v)) for v in x[:200]]), _bits(reference[:200]))
    assert getattr(portable, name) is portable.REFERENCE[name]  # the scalar API is the definition
    jit = getattr(portable, f"jit_{name}", None)
    if jit is not None:
        assert np.array_equal(_bits([jit(float(v)) for v in x[:500]]), _bits(reference[:500]))


@pytest.mark.parametrize("name", ["atan2", "hypot"])
def test_two_argument_functions_are_their_definitions(name: str) -> None:
    y, x = RNG.normal(0, 10, 3000), RNG.normal(0, 10, 3000)
    y[:8], x[:8] = [0.0, -0.0, 0.0, -0.0, 1.0, -1.0, math.inf, math.nan], [0.0, 0.0, -0.0, -0.0, 0.0, -0.0, 1.0, 1.0]
    reference = np.array([portable.REFERENCE[name](float(a), float(b)) for a, b in zip(y, x)])
    assert np.array_equal(_bits(portable.ufunc(name)(y, x)), _bits(reference))


ULPS = {"sin": 2, "cos": 2, "exp": 2, "expm1": 3, "tanh": 4, "log": 2, "atan": 3}


@pytest.mark.parametrize("name", list(ULPS))
def test_accuracy_within_a_few_units_in_the_last_place(name: str) -> None:

    x = _inputs(name)
    x = x[np.isfinite(x) & (np.abs(x) < 2.0**19) & (np.abs(x) < 700) | (name in ("atan", "tanh")) & np.isfinite(x)]
    if name == "log":
        x = x[x > 0]
    exact = np.array([getattr(math, name)(float(v)) for v in x])
    got = portable.ufunc(name)(x)
    ulp = np.abs(got - exact) / np.spacing(np.maximum(np.abs(exact), 2.2e-308))
    assert ulp.max() <= ULPS[name], f"{name}: {ulp.max()} ulp at x = {x[np.argmax(ulp)]!r}"


def test_atan2_quadrants_and_signed_zeros_follow_c() -> None:
    cases = [
        (0.0, 0.0),
        (-0.0, 0.0),
        (0.0, -0.0),
        (-0.0, -0.0),
        (1.0, 0.0),
        (-1.0, -0.0),
        (0.0, -1.0),
        (-0.0, -1.0),
        (1.0, -1.0),
        (-1.0, -1.0),
        (math.inf, math.inf),
        (-math.inf, -math.inf),
        (3.0, 4.0),
    ]
    for y, x in cases:
        got, want = portable.atan2(y, x), math.atan2(y, x)
        assert got == pytest.approx(want, rel=1e-15, abs=0) and math.copysign(1, got) == math.copysign(1, want)
    ulp = max(
        abs(portable.atan2(float(y), float(x)) - math.atan2(y, x)) / math.ulp(abs(math.atan2(y, x)))
        for y, x in zip(RNG.normal(0, 5, 2000), RNG.normal(0, 5, 2000))
    )
    assert ulp <= 4
    assert portable.asin(0.5) == pytest.approx(math.asin(0.5), rel=1e-15)
    assert portable.acos(-0.25) == pytest.approx(math.acos(-0.25), rel=1e-15)


def test_the_transcendentals_make_no_floating_point_warnings() -> None:
    with np.errstate(all="raise"):
        for name in ("sin", "cos", "exp", "tanh", "atan", "log"):
            portable.ufunc(name)(np.array([0.0, -0.0, 1.0, 3.0, 25.0]))
        portable.ufunc("atan2")(np.zeros(4), np.array([0.0, -0.0, 1.0, -1.0]))


def _box_muller_reference(rng: np.random.Generator, count: int) -> list[float]:
    """The documented transform in plain Python, on the same generator's uniforms."""
    u = rng.random(count + count % 2).tolist()
    out = []
    for i in range(0, len(u), 2):
        radius = math.sqrt(-2.0 * portable.REFERENCE["log"](1.0 - u[i]))
        angle = 2.0 * portable.PI * u[i + 1]
        out += [radius * portable.REFERENCE["cos"](angle), radius * portable.REFERENCE["sin"](angle)]
    return out[:count]


def test_standard_normal_is_box_muller_on_the_generators_uniforms() -> None:
    for count in (1, 3, 4, 1001):
        got = portable.standard_normal(np.random.default_rng(7), count)
        assert np.array_equal(_bits(got), _bits(_box_muller_reference(np.random.default_rng(7), count)))
    a, b = np.random.default_rng(3), np.random.default_rng(3)
    portable.standard_normal(a, 3)
    b.random(4)
    assert a.random() == b.random()  # three draws take four uniforms, nothing more
    big = portable.standard_normal(np.random.default_rng(1), 200_000)
    assert abs(big.mean()) < 0.01 and abs(big.std() - 1.0) < 0.01
    assert abs(np.mean(np.abs(big) > 1.96) - 0.05) < 0.003 and np.abs(big).max() < 6.5


def test_expm_matches_scipy_without_blas() -> None:
    """Accurate to the last bits where the plant's matrices are (A h of norm well below 1/2, no
    squaring), and to 1e-10 of the largest entry for norms up to 10."""
    for _ in range(200):
        n = int(RNG.integers(1, 6))
        small = RNG.normal(size=(n, n)) * RNG.uniform(0.001, 0.1)
        assert np.allclose(expm(small), scipy.linalg.expm(small), rtol=4e-16 * n, atol=1e-17)
        large = RNG.normal(size=(n, n)) * RNG.uniform(0.5, 5.0)
        want = scipy.linalg.expm(large)
        assert np.abs(expm(large) - want).max() <= 1e-10 * np.abs(want).max()
    assert np.array_equal(expm(np.zeros((3, 3))), np.eye(3))


_FLIGHT = """
import numpy as np
from agents.policies.mlp import forward
from agents.policies.policy import ActorPolicy
from agents.policies import path
from vehicles.dynamics.model import Multirotor
from vehicles.dynamics.model_params import VehicleParams, Disturbances
from dataclasses import replace
p = replace(VehicleParams(), disturbances=Disturbances(seed=5, wind_ned=(1.0, -0.5, 0.0), gust_std=0.8,
            position_noise_std=0.05, velocity_noise_std=0.05, attitude_noise_std=0.01))
m = Multirotor(p, (2, 3))
m.reset(airborne=True, position_ned=np.arange(18.0).reshape(2, 3, 3) - 10.0)
actor = ActorPolicy(path("bundled:navigation"), 4.0)
x = np.random.default_rng(2).normal(size=(6, 19))
for k in range(20):
    action = actor.forward(x + k * 0.01)
    ref = np.zeros((2, 3, 3)); ref[..., :2] = action.reshape(2, 3, 2) * 4.0
    m.step(ref, yaw_ref=np.full((2, 3), 0.3 * k), steps=5)
    noisy = m.measured()
out = np.concatenate([m.plant.state.ravel(), m.attitude.ravel(), m.body_rates.ravel(),
                      noisy["position_ned"].ravel(), action.ravel()])
print(out.view(np.int64).tolist())
"""


def _flight(tmp_path: Path, **env: str) -> str:
    done = subprocess.run(
        [sys.executable, "-c", _FLIGHT],
        capture_output=True,
        text=True,
        timeout=300,
        env=dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"), **env),
    )
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout


@pytest.mark.slow  # > 15 s (three fresh compilations); .ci/run runs it
def test_the_compiled_flight_equals_the_same_code_run_as_plain_python(tmp_path: Path) -> None:
    """Model, gusts, noise, actor and attitude outputs, compiled for this CPU, compiled for a
    generic x86-64 (SSE2 only: another instruction set, other vector widths), and with numba
    switched off (every compiled function then runs as the Python it is written in): the same
    bits. numba's own switches, set for the child processes of this test only."""
    host = _flight(tmp_path)
    assert host == _flight(tmp_path, NUMBA_CPU_NAME="generic")
    assert host == _flight(tmp_path, NUMBA_DISABLE_JIT="1")
