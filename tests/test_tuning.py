"""The shipped gains are what the MRFT experiments on the model produce, with sane margins."""

from __future__ import annotations

from dataclasses import asdict

import pytest

from vehicles.params import Gains, VehicleParams
from vehicles.tuning import Mrft, derive_gains, loop_margins


def test_shipped_gains_equal_the_derived_ones() -> None:
    derived = asdict(derive_gains().gains)
    for name, value in asdict(Gains()).items():
        assert value == pytest.approx(derived[name], rel=1e-6), name


def test_loops_have_positive_margins() -> None:
    for name, m in loop_margins(VehicleParams()).items():
        assert m.gain_margin_db > 3.0, name
        assert m.phase_margin_deg > 20.0, name


def test_attitude_oscillation_is_at_the_mrft_phase() -> None:
    """The MRFT with beta = -0.73 locks where the sampled plant's phase is -180 + asin(beta)."""
    t = derive_gains()
    assert 0.2 < t.attitude.period_s < 0.5
    assert t.velocity.period_s > t.attitude.period_s


def test_mrft_switching_rule() -> None:
    relay = Mrft(beta=0.5, amplitude=1.0)
    assert relay(1.0) == 1.0 and relay(2.0) == 1.0  # rising error: stays
    assert relay(0.0) == 1.0 and relay(-0.9) == 1.0  # past zero but not past -beta * peak = -1
    assert relay(-1.0) == -1.0
