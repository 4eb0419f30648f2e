"""The closed-loop model: tracking, batching, payload changes, ground, limits, disturbances."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest

from vehicles.dynamics import kernel
from vehicles.dynamics.model import Multirotor
from vehicles.dynamics.model_params import Disturbances, VehicleParams
from vehicles.dynamics.plant import Ch, Lateral, Yaw

DT = VehicleParams().dt


@dataclass
class StepResponse:
    overshoot_pct: float
    settling_s: float
    """Last time outside a 2 % band."""
    rise_s: float
    """Time to 90 %."""
    decay: float
    """Largest ratio of an error extremum to the one before it, after the first crossing:
    0 when the response crosses once (one overshoot); ringing that dies fast stays well below 1."""


def decay_ratio(err: np.ndarray) -> float:
    """Successive half-wave extrema of ``err`` after the first sign change, largest ratio."""
    crossings = np.flatnonzero(np.diff(np.sign(err)) != 0)
    peaks = [float(np.abs(seg).max()) for seg in np.split(err, crossings + 1)[1:]]
    ratios = [b / a for a, b in zip(peaks[:-1], peaks[1:]) if a > 0.01]  # below 1 % of the step: settled
    return max(ratios, default=0.0)


def hover(batch: tuple[int, ...] = (1, 1), params: VehicleParams | None = None, alt: float = 20.0) -> Multirotor:
    m = Multirotor(params, batch)
    pos = np.zeros(batch + (3,))
    pos[..., 2] = -alt
    m.reset(position_ned=pos, airborne=True)
    return m


def step_response(vref: float, axis: int = 0, seconds: float = 10.0) -> StepResponse:
    m = hover()
    ref = np.zeros((1, 1, 3))
    ref[..., axis] = vref
    samples = []
    for _ in range(int(seconds / DT)):
        m.step(ref)
        samples.append(m.velocity_ned[0, 0, axis])
    v = np.array(samples) / vref
    err = v - 1.0
    outside = np.flatnonzero(np.abs(err) > 0.02)
    return StepResponse(
        overshoot_pct=100 * max(0.0, v.max() - 1.0),
        settling_s=(outside[-1] + 1) * DT if outside.size else 0.0,
        rise_s=(np.flatnonzero(v >= 0.9)[0] + 1) * DT,
        decay=decay_ratio(err),
    )


@pytest.mark.parametrize("vref, max_overshoot, max_settling", [(1.0, 35.0, 4.0), (12.0, 5.0, 6.0), (-1.0, 35.0, 4.0)])
def test_velocity_step_tracks_without_oscillation(
    vref: float, max_overshoot: float, max_settling: float, record_property: Callable[[str, object], None]
) -> None:
    r = step_response(vref)
    record_property("step_response", r)
    print(f"{vref} m/s step: {r}")
    assert r.decay < 0.3, "the error rings: an oscillation"
    assert r.overshoot_pct <= max_overshoot
    assert r.settling_s <= max_settling


def test_climb_step_tracks_without_oscillation() -> None:
    m = hover()
    climb = []
    for _ in range(400):
        m.step(np.array([[[0.0, 0.0, -2.0]]]))
        climb.append(-m.velocity_ned[0, 0, 2] / 2.0)
    err = np.array(climb) - 1.0
    assert abs(err[-1]) < 0.01
    assert err.max() < 0.15
    assert decay_ratio(err) < 0.3


def test_high_speed_step_respects_tilt_limit() -> None:
    m = hover()
    max_tilt = 0.0
    for _ in range(500):
        m.step(np.array([[[12.0, 0.0, 0.0]]]))
        max_tilt = max(max_tilt, float(np.abs(m.attitude[0, 0, 1])))
    lim = m.params.limits.max_tilt
    assert lim * 0.9 < max_tilt <= lim * 1.35  # the attitude loop overshoots its reference a little
    assert abs(m.velocity_ned[0, 0, 0] - 12.0) < 0.3


def test_speed_and_climb_references_are_limited() -> None:
    m = hover()
    for _ in range(1500):
        m.step(np.array([[[30.0, 40.0, -20.0]]]))
    v = m.velocity_ned[0, 0]
    lim = m.params.limits
    assert math.hypot(v[0], v[1]) == pytest.approx(lim.max_speed, rel=1e-3)
    assert v[1] / v[0] == pytest.approx(40.0 / 30.0, rel=1e-3)
    assert -v[2] == pytest.approx(lim.max_climb, rel=1e-3)


def test_batch_of_one_and_batch_of_many_agree_bit_for_bit() -> None:
    rng = np.random.default_rng(3)
    refs = rng.uniform(-10, 10, size=(200, 4, 5, 3))
    many = hover((4, 5))
    payload = rng.uniform(0.0, 0.5, size=(4, 5))
    many.set_payload(payload)
    singles = [[hover() for _ in range(5)] for _ in range(4)]
    for i in range(4):
        for j in range(5):
            singles[i][j].set_payload(payload[i, j])
    for k in range(refs.shape[0]):
        many.step(refs[k], yaw_rate_ref=np.full((4, 5), 0.3))
        for i in range(4):
            for j in range(5):
                singles[i][j].step(refs[k, i, j][None, None], yaw_rate_ref=np.full((1, 1), 0.3))
    for i in range(4):
        for j in range(5):
            s = singles[i][j]
            assert np.array_equal(s.position_ned[0, 0], many.position_ned[i, j])
            assert np.array_equal(s.velocity_ned[0, 0], many.velocity_ned[i, j])
            assert np.array_equal(s.attitude[0, 0], many.attitude[i, j])


def _fly_mixed(batch: tuple[int, ...]) -> np.ndarray:
    """Outputs of a batch with everything that branches: payloads, motors off, yaw targets and
    rates, landings and take-offs."""
    rng = np.random.default_rng(5)
    m = Multirotor(batch=batch)
    m.reset()
    m.motors_on[...] = rng.random(batch) < 0.8
    m.set_payload(np.where(rng.random(batch) < 0.5, 0.4, 0.0))
    out = []
    for _ in range(60):
        ref = rng.uniform(-12, 12, batch + (3,))
        ref[..., 2] = rng.uniform(-3, 3, batch)
        yaw = np.where(rng.random(batch) < 0.5, np.nan, rng.uniform(-4, 4, batch))
        m.step(ref, rng.uniform(-2, 2, batch), yaw, steps=int(rng.integers(1, 12)))
        out.append(np.concatenate([m.position_ned, m.velocity_ned, m.attitude, m.acceleration_ned], axis=-1))
    return np.array(out)


def test_the_parallel_and_the_serial_kernel_agree_bit_for_bit(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(kernel, "PARALLEL_FROM", 10**12)
    serial = _fly_mixed((16, 8))
    monkeypatch.setattr(kernel, "PARALLEL_FROM", 0)
    parallel = _fly_mixed((16, 8))
    assert kernel._closed_loop_parallel.signatures  # the parallel kernel did run
    assert np.array_equal(serial, parallel)


def test_steps_argument_equals_repeated_calls() -> None:
    a, b = hover(), hover()
    ref = np.array([[[3.0, -1.0, 0.5]]])
    a.step(ref, steps=37)
    for _ in range(37):
        b.step(ref)
    assert np.array_equal(a.position_ned, b.position_ned)


def test_payload_drop_climbs_then_recovers_and_lightens_the_lateral_axis() -> None:
    """Documented physics: surplus thrust after the drop -> climb transient; less inertia -> the
    same tilt brakes harder (shorter drag time constant), same steady speed per radian."""
    m = hover(alt=20.0)
    m.set_payload(0.42)  # 30 % of 1.4 kg
    for _ in range(1000):  # settle with the payload: the integrator carries the extra weight
        m.step(np.zeros((1, 1, 3)))
    sag = 20.0 + m.position_ned[0, 0, 2]
    assert 0.02 < sag < 0.2  # the velocity loop lets it sink a little, then holds
    assert m.thrust[0, 0] == pytest.approx(1.3, rel=1e-3)
    before = -m.position_ned[0, 0, 2]
    m.set_payload(0.0)
    climb = []
    for _ in range(1000):
        m.step(np.array([[[0.0, 0.0, 0.0]]]))
        climb.append(-m.velocity_ned[0, 0, 2])
    assert max(climb) > 0.1, "the drop should make the vehicle climb"
    assert -m.position_ned[0, 0, 2] - before == pytest.approx(sag, rel=0.05)  # the same transient, mirrored
    assert abs(climb[-1]) < 0.01
    assert m.thrust[0, 0] == pytest.approx(1.0, rel=1e-3)

    heavy, light = hover(), hover()
    heavy.set_payload(0.42)
    for model in (heavy, light):
        model.plant.state[..., Lateral.VEL, Ch.LAT_N] = 5.0  # coasting north at 5 m/s with zero tilt
        model.plant.step(np.zeros((1, 1, Ch.COUNT)))
    assert light.velocity_ned[0, 0, 0] < heavy.velocity_ned[0, 0, 0]
    ratio = np.log(5.0 / light.velocity_ned[0, 0, 0]) / np.log(5.0 / heavy.velocity_ned[0, 0, 0])
    assert ratio == pytest.approx(1.3, rel=1e-9)  # decay rates scale as 1/m


def test_too_heavy_vehicle_cannot_hold_altitude() -> None:
    m = hover()
    m.set_payload(1.4 * 1.5)  # 2.5x the weight with 2.0x the thrust
    for _ in range(300):
        m.step(np.zeros((1, 1, 3)))
    assert m.velocity_ned[0, 0, 2] > 1.0  # sinking
    assert m.thrust[0, 0] == pytest.approx(m.params.vertical.max_thrust, rel=1e-3)


def test_ground_holds_a_vehicle_with_motors_off_and_it_falls_when_they_stop() -> None:
    m = Multirotor()
    m.reset()
    for _ in range(100):
        m.step(np.array([[[5.0, 0.0, 0.0]]]))
    assert np.array_equal(m.position_ned, np.zeros((1, 1, 3)))
    m = hover(alt=5.0)
    m.motors_on[...] = False
    for _ in range(300):
        m.step(np.zeros((1, 1, 3)))
    assert m.position_ned[0, 0, 2] == 0.0 and bool(m.on_ground[0, 0])


def test_takeoff_from_ground() -> None:
    m = Multirotor()
    m.reset()
    m.motors_on[...] = True
    for _ in range(300):
        m.step(np.array([[[0.0, 0.0, -1.0]]]))
    assert -m.position_ned[0, 0, 2] > 2.0


def test_yaw_reference_is_reached_the_short_way() -> None:
    m = hover()
    target = np.array([[math.radians(170.0)]])
    for _ in range(300):
        m.step(np.zeros((1, 1, 3)), yaw_ref=np.array([[-math.radians(170.0)]]))
    assert m.yaw[0, 0] == pytest.approx(-math.radians(170.0), abs=1e-3)
    m2 = hover()
    m2.plant.state[..., Yaw.ANGLE, Ch.YAW] = target[0, 0]
    m2.step(np.zeros((1, 1, 3)), yaw_ref=np.array([[-math.radians(170.0)]]))
    assert m2.plant.state[0, 0, Yaw.RATE, Ch.YAW] > 0  # turning positive through 180 deg


def test_disturbances_are_off_by_default_and_repeatable_from_the_seed() -> None:
    quiet = hover()
    quiet.step(np.zeros((1, 1, 3)), steps=100)
    assert np.array_equal(quiet.position_ned[0, 0, :2], [0.0, 0.0])

    def windy(seed: int) -> np.ndarray:
        d = Disturbances(wind_ned=(2.0, 0.0, 0.0), gust_std=1.0, position_noise_std=0.1, seed=seed)
        m = hover(params=VehicleParams(disturbances=d))
        m.step(np.zeros((1, 1, 3)), steps=300)
        return np.concatenate([m.position_ned.ravel(), m.measured()["position_ned"].ravel()])

    assert np.array_equal(windy(1), windy(1))
    assert not np.array_equal(windy(1), windy(2))
    w = windy(1)
    assert abs(w[0]) < 0.5  # the position hold is not in the model: wind pushes, velocity loop resists


@pytest.mark.parametrize("windy", [False, True])
def test_a_shared_model_steps_each_vehicle_as_its_own_model_would(windy: bool) -> None:
    """vehicles.shared: K vehicles in one batch, bit for bit what K separate models do; with
    gusts and sensor noise too, each vehicle's drawn from its own seed as it would be alone
    (and read at its own times: vehicle 1 measures twice as often)."""
    from vehicles.autopilot.flight import Reference
    from vehicles.dynamics.shared import SharedModel, SharedParamsError

    refs = [
        Reference(np.array([2.0, -1.0, -0.5]), 0.3, float("nan")),
        Reference(np.array([0.0, 3.0, 0.0]), 0.0, 1.0),
        Reference(np.zeros(3), 0.0, float("nan")),
    ]
    payloads = [0.0, 0.3, 0.1]
    seeds = (7, 3, 12)
    d = (
        Disturbances(wind_ned=(1.0, -2.0, 0.0), gust_std=0.8, position_noise_std=0.05, velocity_noise_std=0.1, seed=0)
        if windy
        else Disturbances()
    )
    shared = SharedModel(VehicleParams(disturbances=d), len(refs), seeds)
    slots = [shared.slot(j) for j in range(len(refs))]
    alone = [Multirotor(VehicleParams(disturbances=dataclasses.replace(d, seed=s))) for s in seeds]
    for slot, model, kg in zip(slots, alone, payloads):
        slot.set_payload(kg)
        model.set_payload(kg)
        slot.motors_on[...] = True
        model.motors_on[...] = True
    for k in range(30):
        shared.step(refs, 10)
        for j, (slot, model, r) in enumerate(zip(slots, alone, refs)):
            model.step(r.velocity_ned[None, None], np.array([[r.yaw_rate]]), np.array([[r.yaw]]), steps=10)
            if windy and (j == 1 or k % 2 == 0):
                got, expected = slot.measured(), model.measured()
                for key in expected:
                    np.testing.assert_array_equal(got[key], expected[key], err_msg=f"{key} of vehicle {j}")
    for slot, model in zip(slots, alone):
        for name in ("position_ned", "velocity_ned", "attitude", "body_rates", "thrust", "on_ground", "payload_kg"):
            np.testing.assert_array_equal(getattr(slot, name), getattr(model, name), err_msg=name)
    assert slots[1].plant.mass_ratio.shape == (1, 1) and slots[1].plant.mass_ratio[0, 0] > 1.0
    with pytest.raises(SharedParamsError):
        slots[0].params = VehicleParams(mass_kg=2.0)


def test_motion_is_position_and_velocity_read_at_once() -> None:
    model = Multirotor(batch=(4, 3))
    rng = np.random.default_rng(3)
    model.plant.state[...] = rng.normal(size=model.plant.state.shape)
    position, velocity = model.motion()
    assert np.array_equal(position, model.position_ned) and np.array_equal(velocity, model.velocity_ned)
