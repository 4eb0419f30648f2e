"""Math that gives the same bits on every x86-64 CPU: the transcendentals of the recorded path.

A recording re-runs bit for bit only if every number on its path comes out the same on any CPU.
IEEE 754 fixes the result of ``+ - * /`` and ``sqrt`` (correctly rounded), but not of ``sin``,
``exp`` or ``tanh``: glibc picks FMA variants of its ``sin``, ``exp``, ``atan`` and ``log`` at
load time on CPUs that have FMA, numpy runs its float64 ``sin``, ``cos``, ``exp``, ``log`` and
``tanh`` through AVX-512 kernels where the CPU has them, and each may differ from the other in
the last bit. So the functions here are written with nothing but correctly rounded operations
in a fixed order: range reductions with split constants, then Taylor polynomials in Horner
form, then an exact scaling (``ldexp``, ``frexp``).

Every function exists twice from one definition:

- as the plain-Python function under its own name (``sin``, ``atan2``, ...), for scalars in
  Python code; it is also the reference (``REFERENCE``) that the tests hold the compiled one to,
  bit for bit, on any machine;
- compiled with numba: ``ufunc("sin")`` for arrays, ``jit_sin`` for other compiled code.
  Compiled without ``fastmath``, LLVM may neither reassociate nor fuse a multiply and an add
  into an FMA, so it computes what the Python text says.

Accuracy (``tests/test_portable.py`` measures it against ``math``): within 2 units in the last
place for ``|x| < 2**19`` in ``sin``/``cos`` (beyond, the reduction loses bits, still the same
bits everywhere), and within 4 for the others.

``hypot`` is ``sqrt(x*x + y*y)``: libm's ``hypot`` differs between libm builds, and the squares
of the distances flown here neither overflow nor underflow.
"""

from __future__ import annotations

import functools
import math
import types
from collections.abc import Callable

import numba
import numpy as np

PI = 3.141592653589793
HALF_PI = 1.5707963267948966
SIXTH_PI = 0.5235987755982989
TWO_OVER_PI = 0.6366197723675814
SQRT3 = 1.7320508075688772
SQRT_HALF = 0.7071067811865476
TAN_PI_12 = 0.2679491924311227
"""2 - sqrt(3): above it, atan's argument is moved by pi/6."""

# pi/2 in three parts; the first two have 33 significant bits, so n * part is exact for |n| < 2**20.
_PIO2_1 = 1.5707963267341256
_PIO2_2 = 6.077100506303966e-11
_PIO2_3 = 2.0222662487959506e-21
# ln 2 in two parts; the first has 32 significant bits, so n * part is exact for any exponent n.
_LN2_HI = 0.6931471803691238
_LN2_LO = 1.9082149292705877e-10
_INV_LN2 = 1.4426950408889634

# Taylor coefficients, highest order first (Horner), as correctly rounded quotients.
_SIN = tuple((-1.0) ** k / math.factorial(2 * k + 1) for k in range(9, 0, -1))
"""sin r = r + r z (c3 + z (c5 + ...)), z = r^2, up to r^19 (|r| <= pi/4: the next term < 1e-19)."""
_COS = tuple((-1.0) ** k / math.factorial(2 * k) for k in range(9, 0, -1))
"""cos r = 1 + z (c2 + z (c4 + ...)), up to r^18."""
_EXP = tuple(1.0 / math.factorial(k) for k in range(14, 0, -1))
"""exp r = 1 + r (1 + r (1/2 + ...)), up to r^14 (|r| <= ln2 / 2)."""
_EXPM1 = tuple(1.0 / math.factorial(k) for k in range(20, 1, -1))
"""expm1 x = x + x^2 (1/2 + x (1/6 + ...)), up to x^20 (|x| <= 1)."""
_ATAN = tuple((-1.0) ** k / (2 * k + 1) for k in range(14, 0, -1))
"""atan t = t + t z (-1/3 + z (1/5 - ...)), up to t^29 (|t| <= 2 - sqrt 3)."""
_LOG = tuple(1.0 / (2 * k + 1) for k in range(12, 0, -1))
"""log m = 2 s (1 + z (1/3 + z (1/5 + ...))), s = (m - 1) / (m + 1), up to s^25 (|s| <= 0.1716)."""


def _horner(coefficients: tuple[float, ...], z: float) -> float:
    """``c[0] z^(n-1) + ... + c[n-1]``, the highest order first."""
    acc = 0.0
    for c in coefficients:
        acc = acc * z + c
    return acc


def _reduce_quadrant(x: float) -> tuple[float, int]:
    """``x = n pi/2 + r`` with ``|r| <= pi/4`` (Cody-Waite, three parts): ``(r, n mod 4)``."""
    n = math.floor(x * TWO_OVER_PI + 0.5)
    r = ((x - n * _PIO2_1) - n * _PIO2_2) - n * _PIO2_3
    return r, n % 4


def _sin_kernel(r: float) -> float:
    z = r * r
    return r + r * z * _horner(_SIN, z)


def _cos_kernel(r: float) -> float:
    z = r * r
    return 1.0 + z * _horner(_COS, z)


def _sin_in_quadrant(r: float, quadrant: int) -> float:
    """``sin(r + quadrant pi/2)`` for ``|r| <= pi/4``."""
    quadrant %= 4
    if quadrant == 0:
        return _sin_kernel(r)
    if quadrant == 1:
        return _cos_kernel(r)
    if quadrant == 2:
        return -_sin_kernel(r)
    return -_cos_kernel(r)


def _sin(x: float) -> float:
    if not math.isfinite(x):
        return math.nan
    r, quadrant = _reduce_quadrant(x)
    return _sin_in_quadrant(r, quadrant)


def _cos(x: float) -> float:
    """``sin`` one quadrant on: the same kernels, so cos and sin agree exactly where they should."""
    if not math.isfinite(x):
        return math.nan
    r, quadrant = _reduce_quadrant(x)
    return _sin_in_quadrant(r, quadrant + 1)


def _exp(x: float) -> float:
    if x != x:
        return x
    if x > 709.782712893384:
        return math.inf
    if x < -745.1332191019412:
        return 0.0
    n = math.floor(x * _INV_LN2 + 0.5)
    r = (x - n * _LN2_HI) - n * _LN2_LO
    return math.ldexp(1.0 + r * _horner(_EXP, r), n)


def _expm1(x: float) -> float:
    if -1.0 <= x <= 1.0:
        return x + x * x * _horner(_EXPM1, x)
    return _exp(x) - 1.0


def _tanh(x: float) -> float:
    a = abs(x)
    if a != a:
        return x
    if a > 22.0:
        t = 1.0
    elif a < 3.725290298461914e-09:  # 2**-28: tanh x = x to the last bit
        t = a
    else:
        e = _expm1(2.0 * a)
        t = e / (e + 2.0)
    return math.copysign(t, x)


def _log(x: float) -> float:
    if x != x or x < 0.0:
        return math.nan
    if x == 0.0:
        return -math.inf
    if x == math.inf:
        return x
    m, e = math.frexp(x)
    if m < SQRT_HALF:
        m, e = 2.0 * m, e - 1
    f = m - 1.0
    s = f / (2.0 + f)
    z = s * s
    return e * _LN2_HI + (2.0 * s + 2.0 * s * z * _horner(_LOG, z) + e * _LN2_LO)


def _atan(x: float) -> float:
    if x != x:
        return x
    t = abs(x)
    divisor = max(t, 1.0)
    invert = divisor > 1.0  # decided on the divisor: were it decided on t, LLVM would know that
    inverse = 1.0 / divisor  # the divisor is t here, divide by t ahead of the branch, and raise a
    if invert:  # spurious divide-by-zero flag for t = 0 (no wrong value)
        t = inverse
    shifted = t > TAN_PI_12
    if shifted:
        t = (t * SQRT3 - 1.0) / (SQRT3 + t)
    a = t + t * (t * t) * _horner(_ATAN, t * t)
    if shifted:
        a += SIXTH_PI
    if invert:
        a = HALF_PI - a
    return -a if x < 0.0 else a


def _atan2(y: float, x: float) -> float:
    """C's ``atan2`` quadrants, signed zeros included; both infinite gives +-pi/4 or +-3pi/4."""
    if x != x or y != y:
        return math.nan
    if math.isinf(x) and math.isinf(y):
        a = HALF_PI / 2.0 if x > 0.0 else 3.0 * HALF_PI / 2.0
        return math.copysign(a, y)
    if x == 0.0:
        if y == 0.0:
            return math.copysign(PI if math.copysign(1.0, x) < 0.0 else 0.0, y)
        return math.copysign(HALF_PI, y)
    q = y / (x if x != 0.0 else 1.0)  # the divisor is x below; see _atan
    if x > 0.0:
        return _atan(q)
    return math.copysign(PI, y) + _atan(q)


def _hypot(x: float, y: float) -> float:
    return math.sqrt(x * x + y * y)


REFERENCE: dict[str, Callable[..., float]] = {
    "sin": _sin,
    "cos": _cos,
    "exp": _exp,
    "expm1": _expm1,
    "tanh": _tanh,
    "log": _log,
    "atan": _atan,
    "atan2": _atan2,
    "hypot": _hypot,
}
"""The plain-Python definitions, by name: what each ufunc must reproduce bit for bit."""


def _compiled() -> dict[str, Callable[..., float]]:
    """Every function above compiled with numba (lazily: at its first call, or inside the
    compiled code that calls it), in a namespace of its own where the helpers each calls are the
    compiled helpers (the plain ones stay plain Python)."""
    namespace = dict(globals())
    helpers = (_horner, _reduce_quadrant, _sin_kernel, _cos_kernel, _sin_in_quadrant, *REFERENCE.values())
    for f in helpers:
        namespace[f.__name__] = numba.njit(types.FunctionType(f.__code__, namespace, f.__name__))
    return {name: namespace[f.__name__] for name, f in REFERENCE.items()}


sin, cos, exp, expm1, tanh, log, atan, atan2, hypot = _sin, _cos, _exp, _expm1, _tanh, _log, _atan, _atan2, _hypot
"""The definitions, in plain Python: for scalars in Python code (1-3 us a call, nothing to load)."""


def asin(x: float) -> float:
    """``atan2(x, sqrt((1 - x)(1 + x)))``, for |x| <= 1."""
    return atan2(x, math.sqrt((1.0 - x) * (1.0 + x)))


def acos(x: float) -> float:
    """``atan2(sqrt((1 - x)(1 + x)), x)``, for |x| <= 1."""
    return atan2(math.sqrt((1.0 - x) * (1.0 + x)), x)


_JIT = _compiled()
jit_sin, jit_cos, jit_exp, jit_tanh, jit_log, jit_hypot = (
    _JIT[n] for n in ("sin", "cos", "exp", "tanh", "log", "hypot")
)
"""The compiled scalar functions, for other compiled code (``vehicles.dynamics.kernel``, ``agents.policies.mlp``)."""


@functools.cache
def ufunc(name: str) -> np.ufunc:
    """The compiled numba ufunc of the function ``name``, for arrays: float64 in and out (float32
    is widened first). Built, or loaded from numba's cache, at its first request (about 50 ms), so
    a process pays only for the ones it uses."""
    signature = ["float64(float64, float64)"] if name in ("atan2", "hypot") else ["float64(float64)"]
    return numba.vectorize(signature, cache=True)(_JIT[name])


@numba.njit(cache=True)
def _box_muller(uniform: np.ndarray, out: np.ndarray) -> None:
    """Pairs of uniforms in [0, 1) (u1, u2) -> pairs of normals r (cos, sin) of 2 pi u2, with
    r = sqrt(-2 log(1 - u1)); ``out`` holds ``len(uniform)`` of them."""
    for i in range(0, uniform.shape[0], 2):
        radius = math.sqrt(-2.0 * jit_log(1.0 - uniform[i]))
        angle = 2.0 * PI * uniform[i + 1]
        out[i] = radius * jit_cos(angle)
        out[i + 1] = radius * jit_sin(angle)


def standard_normal(rng: np.random.Generator, count: int) -> np.ndarray:
    """(count,) standard normal draws with the same bits on every CPU.

    numpy's own ``standard_normal`` (a ziggurat) computes its rare tail draws with libm's
    ``log1p``; this is Box-Muller on the generator's uniform doubles, which are its integer
    bits times 2**-53 exactly. It takes two uniforms per pair of normals, ``count`` rounded up
    to even, so the stream a generator is at after a call depends only on the counts asked.
    """
    uniform = rng.random(count + count % 2)
    out = np.empty_like(uniform)
    _box_muller(uniform, out)
    return out[:count]
