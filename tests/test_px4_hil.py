"""The identified model as PX4's simulator (``simulator_mavlink``, issue 30), without PX4: a
fabricated PX4 that connects over TCP and answers each HIL_SENSOR with HIL_ACTUATOR_CONTROLS, as
PX4 does in lockstep. PX4 itself flies the same interface in tests/test_px4_sitl.py."""

from __future__ import annotations

import math
import socket
import threading
from collections.abc import Iterator
from contextlib import contextmanager

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from contracts import bus
from contracts.geo import Home
from contracts.messages import parse_json
from harness.run.ports import free_port
from vehicles.dynamics.model_params import GRAVITY, VehicleParams
from vehicles.firmware_physics.hil_sensors import BARO, EVERY_STEP, QUIET, HilSensors, SensorNoise, isa
from vehicles.firmware_physics.magnetic import tables
from vehicles.firmware_physics.mixer import FRAMES, PX4_IRIS, Mix
from vehicles.firmware_physics.px4_hil import ARMED, LINEAR, HilServer, HilSession, Px4HilConfig
from vehicles.firmware_physics.run_link import BusRecord, TickGate
from vehicles.firmware_physics.servo_physics import ServoMapping, ServoPhysics, ned_to_body

HOME = Home()
IRIS = FRAMES["px4-iris"]
HOVER = 0.5
"""Every motor at half its most: the model's weight (``VerticalParams.max_thrust`` = 2)."""


def session(noise: SensorNoise = QUIET, airborne: bool = False) -> HilSession:
    physics = ServoPhysics(VehicleParams(), ServoMapping(frame="px4-iris", motor=LINEAR), rate_hz=250)
    if airborne:
        physics.start((0.0, 0.0, -10.0), airborne=True)
    return HilSession(physics, HilSensors(HOME, noise, seed=1))


def controls(time_usec: int, outputs: tuple[float, ...], armed: bool = True) -> mavlink.MAVLink_message:
    padded = list(outputs) + [0.0] * (16 - len(outputs))
    return mavlink.MAVLink_hil_actuator_controls_message(time_usec, padded, ARMED if armed else 0, 1)


def decode(data: bytes) -> list[mavlink.MAVLink_message]:
    return mavlink.MAVLink(None).parse_buffer(data) or []


def fly(s: HilSession, outputs: tuple[float, ...], steps: int) -> list[mavlink.MAVLink_message]:
    """``steps`` steps, each answered as PX4 answers it; the messages of the last."""
    sent = decode(s.step())
    for _ in range(steps - 1):
        s.take(controls(s.sent_usec, outputs))
        sent = decode(s.step())
    return sent


def test_each_step_sends_the_sensors_at_the_models_time_and_a_gps_fix_ten_times_a_second() -> None:
    s = session()
    times, fixes = [], 0
    for _ in range(250):
        for m in decode(s.step()):
            if m.get_type() == "HIL_SENSOR":
                times.append(m.time_usec)
                assert m.fields_updated == EVERY_STEP and m.id == 0
            else:
                assert m.get_type() == "HIL_GPS"
                fixes += 1
        s.take(controls(s.sent_usec, (0.0,) * 4, armed=False))
    assert times == [4000 * (k + 1) for k in range(250)]  # PX4's clock: the physics' own
    assert fixes == 11 and s.counts["answers"] == 250  # at 0.004 s, then 0.1, 0.2, ... 1.0 s


def test_at_rest_the_sensors_read_gravity_the_isa_pressure_and_the_field_at_home() -> None:
    sensor, gps = fly(session(), (0.0,) * 4, 250)
    assert (sensor.xacc, sensor.yacc, sensor.zacc) == pytest.approx((0.0, 0.0, -GRAVITY), abs=1e-4)
    assert (sensor.xgyro, sensor.ygyro, sensor.zgyro) == pytest.approx((0.0, 0.0, 0.0), abs=1e-6)
    pressure, temperature = isa(HOME.alt_m)
    assert sensor.abs_pressure == pytest.approx(pressure / 100, rel=1e-6)
    assert sensor.temperature == pytest.approx(temperature - 273.15, abs=1e-4)
    assert sensor.pressure_alt == pytest.approx(HOME.alt_m, abs=1e-3)
    north, east, down = tables().field_ned(HOME.lat_deg, HOME.lon_deg)
    assert (sensor.xmag, sensor.ymag, sensor.zmag) == pytest.approx((north, east, down), abs=1e-6)
    assert (gps.lat, gps.lon, gps.alt) == (
        round(HOME.lat_deg * 1e7),
        round(HOME.lon_deg * 1e7),
        round(HOME.alt_m * 1e3),
    )
    assert gps.fix_type == 3 and gps.vel == 0 and gps.cog == 65535


def test_the_isa_against_its_published_table() -> None:
    """The ICAO standard atmosphere: 1013.25 hPa and 15 C at sea level, 898.75 hPa and 8.5 C at
    1000 m, 794.95 hPa at 2000 m."""
    assert isa(0.0) == (101325.0, 288.15)
    assert isa(1000.0)[0] == pytest.approx(89874.6, abs=1.0) and isa(1000.0)[1] == pytest.approx(281.65)
    assert isa(2000.0)[0] == pytest.approx(79495.2, abs=1.0)


@pytest.mark.parametrize(
    "lat, lon, declination",
    [(-50, -180, 31.7), (-50, 20, -34.2), (-50, 90, -52.3), (-45, 30, -40.2), (47.397742, 8.545594, 3.4)],
)
def test_the_field_has_the_declination_of_pxs_own_lookup(lat: float, lon: float, declination: float) -> None:
    """Values of PX4's ``test_geo_lookup.cpp`` (its table's declination, within its tolerance), and
    Zurich, PX4 SITL's home."""
    north, east, _ = tables().field_ned(lat, lon)
    assert math.degrees(math.atan2(east, north)) == pytest.approx(declination, abs=1.5)


def test_a_grid_point_of_the_tables_is_read_as_it_is() -> None:
    t = tables()
    assert t.lookup(t.declination, -50.0, 20.0) == t.declination[4][20]
    assert t.lookup(t.inclination, 90.0, 180.0) == t.inclination[18][36]


def test_the_sensors_feel_the_attitude_the_field_turns_with_the_body() -> None:
    s = session(airborne=True)
    # right motors (PY > 0: rotors 0 and 3) lower: a roll to the right
    fly(s, tuple(HOVER - 0.05 if r.py > 0 else HOVER + 0.05 for r in PX4_IRIS), 50)
    truth = s.physics.truth()
    assert truth.attitude[0] > 0.01  # rolled right
    sensor = next(m for m in decode(s.step()) if m.get_type() == "HIL_SENSOR")
    expected = ned_to_body(tables().field_ned(HOME.lat_deg, HOME.lon_deg), s.physics.truth().attitude)
    assert (sensor.xmag, sensor.ymag, sensor.zmag) == pytest.approx(expected, abs=1e-6)


def test_px4s_outputs_are_its_pwm_and_the_iris_geometry_is_inverted_exactly() -> None:
    s = session(airborne=True)
    fly(s, (HOVER,) * 4, 250)
    assert s.physics.pwm == (1500,) * 4 and s.armed
    assert s.physics.truth().position[2] == pytest.approx(-10.0, abs=0.05)  # half thrust holds it
    for mix in (Mix(0.5, 0.1, 0.0, 0.0), Mix(0.4, -0.05, 0.08, 0.02), Mix(0.6, 0.0, 0.0, -0.1)):
        got = IRIS.unmix(IRIS.mix(mix).tolist())  # the Iris' columns are not orthogonal: a full solve
        assert (got.throttle, got.roll, got.pitch, got.yaw) == pytest.approx(
            (mix.throttle, mix.roll, mix.pitch, mix.yaw), abs=1e-12
        )


def test_a_restarted_px4_starts_the_vehicle_over() -> None:
    s = session(airborne=True)
    fly(s, (HOVER,) * 4, 100)
    s.restart()
    assert s.counts["restarts"] == 1 and s.physics.time_s == 0.0 and not s.armed
    assert next(m for m in decode(s.step()) if m.get_type() == "HIL_SENSOR").time_usec == 4000


@pytest.mark.parametrize(
    "outputs, reason",
    [
        ((math.nan, 0.5, 0.5, 0.5), "refused controls not finite"),
        ((math.inf, 0.5, 0.5, 0.5), "refused controls not finite"),
        ((1.5, 0.5, 0.5, 0.5), "refused controls range"),
        ((-0.2, 0.5, 0.5, 0.5), "refused controls range"),
    ],
)
def test_outputs_out_of_range_are_refused_and_counted(outputs: tuple[float, ...], reason: str) -> None:
    s = session()
    s.step()
    s.take(controls(s.sent_usec, outputs))
    assert s.counts[reason] == 1 and not s.answer_received and s.physics.pwm == (1000,) * 4


def test_controls_of_an_older_step_are_stale_not_an_answer() -> None:
    s = session()
    s.step()
    old = s.sent_usec
    s.take(controls(old, (0.0,) * 4))
    s.step()
    s.take(controls(old, (HOVER,) * 4))
    assert s.counts["stale"] == 1 and not s.answer_received


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=600))
def test_any_bytes_from_px4_are_taken_or_refused_never_raised(data: bytes) -> None:
    s = session()
    s.step()
    s.receive(data)
    s.receive(mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 0, 3).pack(mavlink.MAVLink(None, 1, 1)) + data)
    s.step()  # and it steps on


@contextmanager
def fake_px4(address: tuple[str, int], answers: threading.Event, stop: threading.Event) -> Iterator[list[int]]:
    """A fabricated PX4: connects, says HEARTBEAT, answers each HIL_SENSOR at hover while
    ``answers`` is set; yields the sensor times it received."""
    seen: list[int] = []

    def run() -> None:
        mav = mavlink.MAVLink(None, 1, 1)
        with socket.create_connection(address, timeout=5) as sock:
            sock.sendall(mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 0, 3).pack(mav))
            sock.settimeout(0.1)
            while not stop.is_set():
                try:
                    data = sock.recv(65536)
                except TimeoutError:
                    continue
                if not data:
                    return
                for m in mav.parse_buffer(data) or []:
                    if m.get_type() == "HIL_SENSOR":
                        seen.append(m.time_usec)
                        if answers.is_set():
                            sock.sendall(controls(m.time_usec, (HOVER,) * 4).pack(mav))

    thread = threading.Thread(target=run)
    thread.start()
    try:
        yield seen
    finally:
        stop.set()
        thread.join(10)


def test_over_tcp_the_physics_waits_for_each_answer_once_px4_answers() -> None:
    """Lockstep: after PX4's first answer no step goes on without its own answer (free-running,
    the steps come as fast as the answers do); before it, the steps keep to real time."""
    s = session(airborne=True)
    server = HilServer(s, ("127.0.0.1", 0), free_run=True)
    answers, stop = threading.Event(), threading.Event()
    thread = threading.Thread(target=server.serve, kwargs={"until": lambda: s.physics.time_s >= 2.0})
    thread.start()
    try:
        with fake_px4(server.address, answers, stop) as seen:
            answers.set()
            thread.join(30)
    finally:
        server.stop()
        thread.join(10)
        server.close()
    assert s.physics.time_s == pytest.approx(2.0)
    assert s.counts["answers"] >= 490 and s.counts["late"] == 0
    assert seen[-5:] == [seen[-1] - 4000 * k for k in range(4, -1, -1)]
    assert s.physics.truth().position[2] == pytest.approx(-10.0, abs=0.2) and server.failures == 0


def test_in_lockstep_px4_is_held_at_each_tick_until_its_agent_decided_on_it() -> None:
    """TickGate over the HIL link: PX4 never runs past the tick whose decision is not made, and
    each truth says where the vehicle is at that tick; the physics is recorded."""
    endpoint, period = f"tcp/127.0.0.1:{free_port()}", 0.02  # 5 steps a tick
    with bus.open_session(endpoint, router=True) as router:
        keys = bus.Keys("hil1")
        truths = bus.Inbox(router, keys.vehicle(0, "truth"))
        physics = bus.Inbox(router, keys.vehicle(0, "physics"))
        states = bus.Publisher(router, keys.agent(0, "state"))
        record = BusRecord(endpoint, "hil1", 0, epoch_ns=0, lockstep=True)
        s = session(airborne=True)
        server = HilServer(s, ("127.0.0.1", 0), record, TickGate(record, period, (5.0, -3.0)))
        answers, stop = threading.Event(), threading.Event()
        answers.set()
        thread = threading.Thread(target=server.serve)
        token = bus.declare_alive(router, keys, "agent", 0)
        try:
            thread.start()
            with fake_px4(server.address, answers, stop) as seen:
                for k in range(6):
                    truth = truths.get(10.0)
                    assert truth.time_ns == round(k * period * 1e9)
                    assert len(seen) == 5 * k  # held at t_k: not a step past it
                    where = parse_json(truth.payload)
                    assert where["position"][0] == pytest.approx(5.0, abs=1e-6) and where["armed"] == (k > 0)
                    states.put(truth.time_ns, b"{}")  # the agent decided on tick k
                recorded = parse_json(physics.get(10.0).payload)
        finally:
            server.stop()
            thread.join(15)
            token.undeclare()
            record.close()
            server.close()
    assert recorded["pwm"][:4] in ([1000] * 4, [1500] * 4) and recorded["counts"]["steps"] >= 1


def test_the_config_refuses_what_it_cannot_fly() -> None:
    with pytest.raises(ValueError, match="--frame"):
        Px4HilConfig(frame="quad-x")
    with pytest.raises(ValueError, match="--rate"):
        Px4HilConfig(rate_hz=20)
    with pytest.raises(ValueError, match="invalid home"):
        Px4HilConfig(home=(95.0, 0.0, 0.0))


def test_the_noise_is_drawn_from_the_seed() -> None:
    def reading(seed: int) -> tuple[float, ...]:
        s = HilSession(
            ServoPhysics(VehicleParams(), ServoMapping(frame="px4-iris", motor=LINEAR), rate_hz=250),
            HilSensors(HOME, SensorNoise(), seed=seed),
        )
        m = decode(s.step())[0]
        return (m.xacc, m.ygyro, m.zmag, m.abs_pressure)

    assert reading(3) == reading(3) != reading(4)
    assert abs(reading(3)[0]) < 0.2 and BARO & EVERY_STEP == BARO


def test_a_firmware_that_boots_first_runs_on_until_its_agent_comes_then_the_runs_clock_starts() -> None:
    """PX4 runs its start-up script on the simulator's clock: its gate lets the physics run (at real
    time) until the agent is there; the run's t = 0 is then, and the recording is stamped from it."""
    endpoint, period = f"tcp/127.0.0.1:{free_port()}", 0.02
    with bus.open_session(endpoint, router=True) as router:
        keys = bus.Keys("hil2")
        truths = bus.Inbox(router, keys.vehicle(0, "truth"))
        physics = bus.Inbox(router, keys.vehicle(0, "physics"))
        states = bus.Publisher(router, keys.agent(0, "state"))
        record = BusRecord(endpoint, "hil2", 0, epoch_ns=0, lockstep=True)
        s = session(airborne=True)
        gate = TickGate(record, period, (0.0, 0.0), boots_first=True)
        server = HilServer(s, ("127.0.0.1", 0), record, gate)
        answers, stop = threading.Event(), threading.Event()
        answers.set()
        thread = threading.Thread(target=server.serve)
        token = None
        try:
            thread.start()
            with fake_px4(server.address, answers, stop):
                booted = threading.Event()
                while not booted.wait(0.05):  # PX4 booting: the physics runs on without any agent
                    if s.physics.time_s >= 0.3:
                        booted.set()
                token = bus.declare_alive(router, keys, "agent", 0)
                for k in range(3):
                    truth = truths.get(10.0)
                    assert truth.time_ns == round(k * period * 1e9)
                    states.put(truth.time_ns, b"{}")
                origin = gate.origin_s
                first = physics.get(10.0)
        finally:
            server.stop()
            thread.join(15)
            if token is not None:
                token.undeclare()
            record.close()
            server.close()
    assert gate.started and origin >= 0.3
    recorded = parse_json(first.payload)
    assert recorded["time_s"] >= origin and first.time_ns == round((recorded["time_s"] - origin) * 1e9)
