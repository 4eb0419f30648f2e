"""95 % intervals for an evaluation's rows: Wilson for rates, exact Poisson for event rates,
Student's t for means."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from scipy import stats

LEVEL = 0.95
Z = float(stats.norm.ppf(0.5 + LEVEL / 2))
"""1.96: the normal quantile of a two-sided 95 % interval."""


def wilson(successes: int, trials: int) -> tuple[float, float]:
    """Wilson's score interval of a rate ``successes / trials`` (sound at 0 % and 100 %, where
    the normal approximation collapses to a point)."""
    if trials <= 0:
        raise ValueError("a rate needs at least one trial")
    p = successes / trials
    z2 = Z * Z / trials
    centre = (p + z2 / 2) / (1 + z2)
    half = Z * math.sqrt(p * (1 - p) / trials + z2 / (4 * trials)) / (1 + z2)
    return max(0.0, min(p, centre - half)), min(1.0, max(p, centre + half))  # p inside, to the last bit


def poisson_rate(events: int, exposure: float) -> tuple[float, float, float]:
    """Events per unit of ``exposure`` and its exact (Garwood) interval."""
    if exposure <= 0:
        raise ValueError("a rate needs a positive exposure")
    alpha = 1 - LEVEL
    lo = 0.0 if events == 0 else float(stats.chi2.ppf(alpha / 2, 2 * events)) / 2
    hi = float(stats.chi2.ppf(1 - alpha / 2, 2 * events + 2)) / 2
    return events / exposure, lo / exposure, hi / exposure


def mean_interval(x: npt.ArrayLike) -> tuple[float, float, float] | None:
    """The mean of ``x`` and Student's t interval of it; None when ``x`` is empty. One value has
    no spread: its interval is the value itself."""
    a = np.asarray(x, dtype=float)
    if len(a) == 0:
        return None
    mean = float(np.mean(a))
    if len(a) == 1:
        return mean, mean, mean
    half = float(stats.t.ppf(0.5 + LEVEL / 2, len(a) - 1)) * float(np.std(a, ddof=1)) / math.sqrt(len(a))
    return mean, mean - half, mean + half
