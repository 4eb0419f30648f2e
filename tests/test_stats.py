"""The evaluation's 95 % intervals (``agents.learning.stats``) against published values."""

from __future__ import annotations

import numpy as np
import pytest

from agents.learning import stats


def test_wilson_matches_the_textbook_values_and_holds_at_the_edges() -> None:
    assert stats.wilson(5, 10) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    assert stats.wilson(0, 10) == pytest.approx((0.0, 0.2775), abs=1e-4)  # not a point at 0 %
    assert stats.wilson(100, 100) == pytest.approx((0.9630, 1.0), abs=1e-4)
    for k in range(0, 101):
        lo, hi = stats.wilson(k, 100)
        assert lo <= k / 100 <= hi  # the rate itself lies inside, to the last bit
    with pytest.raises(ValueError):
        stats.wilson(0, 0)


def test_the_exact_poisson_interval_of_an_event_rate() -> None:
    assert stats.poisson_rate(0, 1.0) == pytest.approx((0.0, 0.0, 3.6889), abs=1e-4)  # the "rule of 3.7"
    assert stats.poisson_rate(5, 2.0) == pytest.approx((2.5, 1.6235 / 2, 11.6683 / 2), abs=1e-4)
    with pytest.raises(ValueError):
        stats.poisson_rate(1, 0.0)


def test_students_t_interval_of_a_mean() -> None:
    interval = stats.mean_interval(np.array([1.0, 2.0, 3.0]))
    assert interval is not None
    mean, lo, hi = interval
    assert (mean, hi - mean) == pytest.approx((2.0, 4.3027 / 3**0.5), abs=1e-4)
    assert stats.mean_interval(np.array([])) is None
    assert stats.mean_interval(np.array([4.0])) == (4.0, 4.0, 4.0)
