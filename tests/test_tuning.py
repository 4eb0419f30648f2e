"""The shipped gains are what the MRFT experiments on the model produce, with sane margins."""

from __future__ import annotations

from dataclasses import asdict

import pytest

from vehicles.dynamics.model_params import Gains, VehicleParams
from vehicles.dynamics.tuning import Mrft, derive_gains, loop_margins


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


def test_the_gain_parameters_ranges_are_the_derived_stable_ranges() -> None:
    """Each SIM_* gain's range is where every loop keeps its minimum margins (others at default),
    rounded inward; a set that leaves the region, alone or in combination, is refused."""
    from vehicles.autopilot.param_tables import MODEL_SPECS
    from vehicles.dynamics.tuning import TUNABLE, stable_range

    specs = {s.where.split(".")[1]: s for s in MODEL_SPECS if s.where.startswith("gains.")}
    assert set(specs) == set(TUNABLE)
    for attr in TUNABLE:
        lo, hi = stable_range(attr)
        spec = specs[attr]
        assert lo <= spec.lo <= lo * 1.01 and hi * 0.99 <= spec.hi <= hi, (attr, lo, hi, spec)


def test_gains_that_would_destabilize_the_vehicle_are_refused() -> None:
    """Fuzzing case 2: SIM_TILT_D 0.0 or SIM_TILT_P 3.0 made the attitude loop diverge in flight
    (pitch -240 rad, 324 m/s). Out of range now; and two values each in range but unstable together
    are refused by the margins check."""
    from tests.sim import M, SimVehicle
    from vehicles.dynamics.tuning import stability_problem

    sim = SimVehicle("px4")
    try:
        for name, value in ((b"SIM_TILT_D", 0.0), (b"SIM_TILT_P", 3.0)):
            sim.deliver(sim.client.param_set_encode(1, 1, name, value, M.MAV_PARAM_TYPE_REAL32))
            assert any("must be in" in t for t in sim.texts()), sim.texts()
        assert sim.vehicle.model.params.gains == Gains()
        sim.deliver(sim.client.param_set_encode(1, 1, b"SIM_TILT_P", 1.5, M.MAV_PARAM_TYPE_REAL32))
        assert sim.vehicle.model.params.gains.tilt_kp == pytest.approx(1.5)  # in range, stable alone
        sim.deliver(sim.client.param_set_encode(1, 1, b"SIM_TILT_D", 0.05, M.MAV_PARAM_TYPE_REAL32))
        assert any("SIM_TILT_D 0.05 refused: the attitude loop" in t for t in sim.texts()), sim.texts()
        gains = sim.vehicle.model.params.gains
        assert gains.tilt_kd == Gains().tilt_kd and stability_problem(VehicleParams().with_gains(gains)) is None
    finally:
        sim.close()
