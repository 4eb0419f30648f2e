"""The identified model as ArduPilot SITL's JSON physics (issue 18), without the firmware: servo
packets fabricated as ``SIM_JSON`` sends them, both sizes, and what the firmware would read back."""

from __future__ import annotations

import math
import signal
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import orjson
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from contracts import bus
from contracts.messages import parse_json
from harness.run.ports import free_port
from vehicles.dynamics.model_params import GRAVITY, Disturbances, VehicleParams
from vehicles.firmware_physics.ardupilot_json import (
    MAGIC_16,
    MAGIC_32,
    JsonServer,
    JsonSession,
    PacketError,
    parse_servo_packet,
    servo_packet,
)
from vehicles.firmware_physics.mixer import FRAMES, Mix, MotorCurve
from vehicles.firmware_physics.run_link import BusRecord, TickGate
from vehicles.firmware_physics.servo_physics import ServoMapping, ServoPhysics, ned_to_body

RATE = 1200
CURVE = MotorCurve()


def pwm_of(mix: Mix, frame: str = "quad-x", outputs: int = 16) -> tuple[int, ...]:
    """The PWM ArduPilot's mixer and thrust curve make of ``mix``, padded to ``outputs``."""
    motors = np.round(CURVE.pwm(FRAMES[frame].mix(mix))).astype(int).tolist()
    return tuple(motors + [1000] * (outputs - len(motors)))


HOVER = Mix(0.5, 0.0, 0.0, 0.0)
"""All motors at half thrust: the model's weight (``VerticalParams.max_thrust`` = 2)."""


def fly(session: JsonSession, pwm: tuple[int, ...], seconds: float, rate: int = RATE, first: int = 0) -> dict:
    """Frames ``first``, ``first + 1``, ... for ``seconds``; the last answer, parsed."""
    answer: bytes | None = b""
    for n in range(first, first + round(seconds * rate)):
        answer = session.handle(servo_packet(rate, n, pwm))
    assert answer is not None
    return orjson.loads(answer)


def answered(session: JsonSession, data: bytes) -> bytes:
    """The session's answer to ``data``, which must be one."""
    answer = session.handle(data)
    assert answer is not None
    return answer


def airborne_session(
    yaw: float = 0.0, params: VehicleParams | None = None, mapping: ServoMapping | None = None
) -> JsonSession:
    physics = ServoPhysics(params, mapping)
    physics.start((0.0, 0.0, -10.0), yaw=yaw, airborne=True)
    return JsonSession(physics)


# ----------------------------------------------------------------------------- the protocol


@pytest.mark.parametrize("outputs, magic, size", [(16, MAGIC_16, 40), (32, MAGIC_32, 72)])
def test_both_packet_sizes_parse(outputs: int, magic: int, size: int) -> None:
    pwm = tuple(range(1000, 1000 + outputs))
    data = servo_packet(400, 123456, pwm)
    assert len(data) == size and int.from_bytes(data[:2], "little") == magic
    packet = parse_servo_packet(data)
    assert (packet.frame_rate_hz, packet.frame_count, packet.pwm) == (400, 123456, pwm)


@pytest.mark.parametrize(
    "data, reason",
    [
        (b"", "short"),
        (b"\x1a", "short"),
        ((1234).to_bytes(2, "little") + bytes(38), "magic"),
        (servo_packet(1200, 1, (1500,) * 16)[:-2], "size"),
        (servo_packet(1200, 1, (1500,) * 32) + b"\x00", "size"),
        (servo_packet(0, 1, (1500,) * 16), "rate"),
        (servo_packet(5, 1, (1500,) * 16), "rate"),
        (servo_packet(60000, 1, (1500,) * 16), "rate"),
    ],
)
def test_a_malformed_packet_is_refused_with_its_reason_and_counted(data: bytes, reason: str) -> None:
    with pytest.raises(PacketError) as refused:
        parse_servo_packet(data)
    assert refused.value.reason == reason
    session = JsonSession(ServoPhysics())
    assert session.handle(data) is None
    assert session.counts == {f"refused {reason}": 1} and session.physics.time_s == 0


def test_the_answer_is_one_json_line_with_every_field_the_firmware_needs() -> None:
    session = JsonSession(ServoPhysics())
    answer = answered(session, servo_packet(RATE, 0, (1000,) * 16))
    assert answer.startswith(b"\n") and answer.endswith(b"\n") and answer.count(b"\n") == 2
    fields = orjson.loads(answer)
    assert set(fields) == {"timestamp", "imu", "position", "velocity", "attitude"}
    assert set(fields["imu"]) == {"gyro", "accel_body"}
    assert fields["timestamp"] == pytest.approx(1 / RATE)


# ----------------------------------------------------------------------------- physics


def test_at_rest_on_the_ground_the_accelerometers_read_minus_g_and_nothing_moves() -> None:
    session = JsonSession(ServoPhysics())
    state = fly(session, (1000,) * 16, 1.0)  # disarmed: PWM at MOT_PWM_MIN
    assert state["imu"]["accel_body"] == pytest.approx([0, 0, -GRAVITY], abs=1e-9)
    assert state["position"] == [0, 0, 0] and state["velocity"] == [0, 0, 0]
    assert state["timestamp"] == pytest.approx(1.0)


LINEAR = ServoMapping(motor=MotorCurve(spin_min=0.0, spin_max=1.0, expo=0.0))
"""MOT_SPIN_MIN = 0, MOT_SPIN_MAX = 1, MOT_THST_EXPO = 0: thrust = (PWM - 1000) / 1000, so hover is
PWM 1500 exactly (the default curve puts it between two whole microseconds)."""


@pytest.mark.parametrize("outputs", [16, 32])
def test_hover_pwm_holds_altitude_in_steady_state(outputs: int) -> None:
    session = airborne_session(mapping=LINEAR)
    hover = (1500,) * 4 + (1000,) * (outputs - 4)
    state = fly(session, hover, 5.0)
    assert state["position"][2] == pytest.approx(-10.0, abs=1e-9)
    assert state["velocity"] == pytest.approx([0, 0, 0], abs=1e-9)
    assert state["imu"]["accel_body"] == pytest.approx([0, 0, -GRAVITY], abs=1e-9)
    assert state["attitude"] == pytest.approx([0, 0, 0], abs=1e-9)


def test_with_the_default_curve_hover_lies_between_two_whole_microseconds() -> None:
    exact = float(CURVE.pwm(np.array([0.5]))[0])
    below, above = airborne_session(), airborne_session()
    sink = fly(below, (math.floor(exact),) * 16, 5.0)["velocity"][2]
    climb = fly(above, (math.ceil(exact),) * 16, 5.0)["velocity"][2]
    assert 0 < sink < 0.2 and -0.2 < climb < 0


def test_more_thrust_climbs_and_the_accelerometers_feel_it() -> None:
    session = airborne_session()
    state = fly(session, pwm_of(Mix(0.6, 0, 0, 0)), 0.5)
    assert state["velocity"][2] < -0.5 and state["position"][2] < -10.0
    assert state["imu"]["accel_body"][2] < -GRAVITY - 1.0


def test_on_the_ground_less_than_hover_thrust_does_not_lift_off_and_more_does() -> None:
    session = JsonSession(ServoPhysics())
    assert fly(session, pwm_of(Mix(0.45, 0, 0, 0)), 2.0)["position"][2] == 0.0
    assert fly(session, pwm_of(Mix(0.9, 0, 0, 0)), 1.0, first=2 * RATE)["position"][2] < -1.0


def test_a_roll_right_input_rolls_right_and_flies_right() -> None:
    session = airborne_session()  # nose north: right is east
    state = fly(session, pwm_of(Mix(0.5, 0.02, 0, 0)), 0.1)
    assert state["imu"]["gyro"][0] > 0 and state["attitude"][0] > 0
    state = fly(session, pwm_of(HOVER), 1.0, first=round(0.1 * RATE))
    assert state["velocity"][1] > 0.1 and abs(state["velocity"][0]) < 1e-9


def test_a_pitch_up_input_pitches_the_nose_up_and_flies_backwards() -> None:
    session = airborne_session()
    state = fly(session, pwm_of(Mix(0.5, 0, 0.02, 0)), 0.1)
    assert state["imu"]["gyro"][1] > 0 and state["attitude"][1] > 0
    state = fly(session, pwm_of(HOVER), 1.0, first=round(0.1 * RATE))
    assert state["velocity"][0] < -0.1


def test_roll_right_flies_south_when_the_nose_points_east() -> None:
    session = airborne_session(yaw=math.pi / 2)
    fly(session, pwm_of(Mix(0.5, 0.02, 0, 0)), 0.1)
    state = fly(session, pwm_of(HOVER), 1.0, first=round(0.1 * RATE))
    assert state["velocity"][0] < -0.1 and abs(state["velocity"][1]) < 1e-6
    assert state["attitude"][0] > 0


def test_a_positive_yaw_input_turns_clockwise_seen_from_above() -> None:
    session = airborne_session()
    state = fly(session, pwm_of(Mix(0.5, 0, 0, 0.05)), 0.5)
    assert state["imu"]["gyro"][2] > 0.1 and state["attitude"][2] > 0


def test_a_tilted_vehicle_feels_gravity_along_its_own_axes() -> None:
    down = ned_to_body((0.0, 0.0, -GRAVITY), (0.0, 0.3, 0.0))
    assert down[0] == pytest.approx(GRAVITY * math.sin(0.3)) and down[2] == pytest.approx(-GRAVITY * math.cos(0.3))
    right = ned_to_body((0.0, 1.0, 0.0), (0.0, 0.0, math.pi / 2))
    assert right == pytest.approx([1.0, 0.0, 0.0])


def test_wind_and_payload_apply_to_these_vehicles_too() -> None:
    windy = airborne_session(params=VehicleParams(disturbances=Disturbances(wind_ned=(3.0, 0.0, 0.0))))
    assert fly(windy, pwm_of(HOVER), 3.0)["velocity"][0] > 0.5
    heavy = airborne_session()
    heavy.physics.set_payload(0.3)
    assert fly(heavy, pwm_of(HOVER), 1.0)["velocity"][2] > 0.3  # sinks: the same thrust, more mass


@pytest.mark.parametrize("frame", sorted(FRAMES))
def test_every_frame_unmixes_what_its_mixer_mixes(frame: str) -> None:
    mix = Mix(0.45, 0.03, -0.02, 0.04)
    back = FRAMES[frame].unmix(FRAMES[frame].mix(mix).tolist())
    assert (back.throttle, back.roll, back.pitch, back.yaw) == pytest.approx((0.45, 0.03, -0.02, 0.04), abs=1e-12)


def test_the_motor_curve_is_ardupilots_linearization_undone() -> None:
    thrust = np.linspace(0.0, 1.0, 11)
    assert CURVE.thrust(CURVE.pwm(thrust).tolist()) == pytest.approx(thrust, abs=1e-12)
    assert CURVE.thrust([900.0, 1000.0, 1100.0, 2100.0, float("nan")]) == [0.0, 0.0, 0.0, 1.0, 0.0]


# ----------------------------------------------------------------------------- frames as they come


def test_a_frame_rate_change_steps_by_the_new_rate_and_the_flight_goes_on_as_before() -> None:
    climb = (1550,) * 4 + (1000,) * 12
    changed, kept = airborne_session(mapping=LINEAR), airborne_session(mapping=LINEAR)
    fly(changed, climb, 1.0)
    state = fly(changed, climb, 2.0, rate=400, first=RATE)
    assert changed.physics.rate_hz == 400 and changed.counts["rate_changes"] == 1
    assert state["timestamp"] == pytest.approx(3.0, abs=1e-12)
    same = fly(kept, climb, 3.0)
    assert state["position"] == pytest.approx(same["position"], abs=1e-9) and state["position"][2] < -12
    assert state["velocity"] == pytest.approx(same["velocity"], abs=1e-9)


def test_a_lost_frame_is_counted_and_the_next_one_steps_once() -> None:
    session = airborne_session()
    fly(session, pwm_of(HOVER), 10 / RATE)
    state = orjson.loads(answered(session, servo_packet(RATE, 13, pwm_of(HOVER))))
    assert session.counts["lost"] == 3 and session.counts["frames"] == 11
    assert state["timestamp"] == pytest.approx(11 / RATE)


def test_a_frame_sent_again_gets_the_same_answer_without_a_step() -> None:
    session = airborne_session()
    first = session.handle(servo_packet(RATE, 0, pwm_of(Mix(0.6, 0, 0, 0))))
    again = session.handle(servo_packet(RATE, 0, pwm_of(Mix(0.6, 0, 0, 0))))
    assert again == first and session.counts["resent"] == 1 and session.physics.time_s == pytest.approx(1 / RATE)


def test_in_lockstep_a_frame_sent_again_is_not_answered_twice() -> None:
    """SITL repeats its frame after a second of wall time without an answer: in lockstep the
    answer is on its way, and a second one would be a frame of its own to the firmware (its
    counter and drivers run again), so a re-run on a faster machine would differ."""
    session = airborne_session()
    session.answer_once = True
    first = session.handle(servo_packet(RATE, 0, pwm_of(Mix(0.6, 0, 0, 0))))
    again = session.handle(servo_packet(RATE, 0, pwm_of(Mix(0.6, 0, 0, 0))))
    assert first is not None and again is None and session.counts["resent"] == 1
    assert session.physics.time_s == pytest.approx(1 / RATE)
    assert session.handle(servo_packet(RATE, 1, pwm_of(Mix(0.6, 0, 0, 0)))) is not None
    assert session.counts["frames"] == 2 and "lost" not in session.counts


def test_a_restarted_firmware_starts_the_vehicle_over() -> None:
    session = JsonSession(ServoPhysics())
    fly(session, pwm_of(Mix(0.9, 0, 0, 0)), 1.0, first=500)
    state = orjson.loads(answered(session, servo_packet(RATE, 0, (1000,) * 16)))
    assert session.counts["restarts"] == 1
    assert state["timestamp"] == pytest.approx(1 / RATE) and state["position"] == [0, 0, 0]


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=80))
def test_fuzz_no_datagram_raises_or_puts_a_nan_in_an_answer(data: bytes) -> None:
    session = JsonSession(ServoPhysics())
    answer = session.handle(data)
    if answer is not None:
        values = orjson.loads(answer)
        flat = [values["timestamp"], *values["position"], *values["velocity"], *values["attitude"]]
        assert all(math.isfinite(v) for v in flat + values["imu"]["gyro"] + values["imu"]["accel_body"])


@settings(max_examples=100, deadline=None)
@given(st.lists(st.integers(0, 65535), min_size=16, max_size=16), st.integers(20, 10_000))
def test_fuzz_any_pwm_at_any_rate_gives_finite_physics(pwm: list[int], rate: int) -> None:
    session = airborne_session()
    for n in range(20):
        state = orjson.loads(answered(session, servo_packet(rate, n, tuple(pwm))))
    flat = [*state["position"], *state["velocity"], *state["attitude"], *state["imu"]["accel_body"]]
    assert all(math.isfinite(v) for v in flat)


# ----------------------------------------------------------------------------- the process


def test_the_server_answers_refuses_garbage_and_stays_up() -> None:
    session = JsonSession(ServoPhysics())
    with JsonServer(session, ("127.0.0.1", 0)) as server, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as firmware:
        firmware.settimeout(5)
        for data in (b"garbage", servo_packet(RATE, 0, (1000,) * 16)):
            firmware.sendto(data, server.address)
            server.answer(*server.sock.recvfrom(4096))
        answer, _ = firmware.recvfrom(4096)
        assert orjson.loads(answer)["timestamp"] == pytest.approx(1 / RATE)
        assert session.counts == {"refused magic": 1, "frames": 1}


def test_a_handlers_bug_is_counted_and_the_server_goes_on(monkeypatch: pytest.MonkeyPatch) -> None:
    session = JsonSession(ServoPhysics())
    with JsonServer(session, ("127.0.0.1", 0)) as server:
        monkeypatch.setattr(session, "handle", lambda data: 1 / 0)
        server.answer(b"x", ("127.0.0.1", 9))
        assert server.failures == 1


def test_python_m_vehicles_serves_the_json_backend_and_stops_on_sigint() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    argv = [sys.executable, "-m", "vehicles", "--backend", "ardupilot-json", "--bind", f"127.0.0.1:{port}"]
    proc = subprocess.Popen(argv, stderr=subprocess.PIPE, text=True)
    assert proc.stderr is not None
    try:
        assert "quad-x physics on udp 127.0.0.1" in proc.stderr.readline()
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as firmware:
            firmware.settimeout(10)
            firmware.sendto(servo_packet(RATE, 0, (1000,) * 32), ("127.0.0.1", port))
            assert "accel_body" in firmware.recvfrom(4096)[0].decode()
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=30) == 0
        assert "frames 1" in proc.stderr.read()
    finally:
        proc.kill()
        proc.wait()


def test_an_unknown_backend_is_refused() -> None:
    done = subprocess.run([sys.executable, "-m", "vehicles", "--backend", "px4-gazebo"], capture_output=True, text=True)
    assert done.returncode == 2 and "one of mavlink, ardupilot-json" in done.stderr


def test_the_scalar_sensors_are_the_models_own_outputs_bit_for_bit() -> None:
    session = airborne_session(yaw=2.5)
    fly(session, pwm_of(Mix(0.55, 0.01, -0.02, 0.03)), 0.7)
    model, sensors = session.physics.model, session.physics.sensors()
    assert sensors.attitude == tuple(model.attitude[0, 0].tolist())
    assert sensors.gyro == tuple(model.body_rates[0, 0].tolist())
    assert sensors.position == tuple(model.position_ned[0, 0].tolist())
    assert sensors.velocity == tuple(model.velocity_ned[0, 0].tolist())
    force = model.acceleration_ned[0, 0].tolist()
    assert sensors.accel_body == ned_to_body((force[0], force[1], force[2] - GRAVITY), sensors.attitude)


@pytest.mark.parametrize("lockstep", [False, True])
def test_on_a_runs_bus_the_physics_and_the_servo_outputs_are_published_every_tenth_of_a_second(
    lockstep: bool,
) -> None:
    """Stamped on the run's clock: in lockstep the physics' own time (the firmware's time is the
    run's: a slow machine must not stamp it into the recorder's future), else the wall clock."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    wall0_ns = time.time_ns()
    with bus.open_session(endpoint, router=True) as router:
        keys = bus.Keys("fw1")
        inbox = bus.Inbox(router, keys.vehicle(2, "physics"), keys.sent("*"))
        record = BusRecord(endpoint, "fw1", 2, epoch_ns=0, lockstep=lockstep)
        session = airborne_session()
        with JsonServer(session, ("127.0.0.1", 0), record) as server:
            for n in range(round(0.35 * RATE)):
                session.handle(servo_packet(RATE, n, pwm_of(HOVER)))
                if n == 7:  # sent again
                    session.handle(servo_packet(RATE, n, pwm_of(HOVER)))
                record.after_frame(session)
            record.close()
        got = [inbox.get(10.0) for _ in range(5)]
    physics = [parse_json(r.payload) for r in got if r.key.endswith("physics")]
    assert [round(m["time_s"], 4) for m in physics] == [round(1 / RATE, 4), 0.1, 0.2, 0.3]
    stamps = [r.time_ns for r in got if r.key.endswith("physics")]
    if lockstep:
        assert stamps == [round(m["time_s"] * 1e9) for m in physics]
    else:
        assert all(s >= wall0_ns for s in stamps)
    assert physics[-1]["pwm"] == list(pwm_of(HOVER)[:4]) and physics[-1]["mix"][0] == pytest.approx(0.5, abs=1e-3)
    assert physics[-1]["position"][2] == pytest.approx(-10.0, abs=0.05) and physics[-1]["counts"]["frames"] == 360
    # what the wall clock decides (a frame sent again after a second) is not recorded in lockstep
    assert ("resent" in physics[-1]["counts"]) is not lockstep
    assert [r for r in got if r.key.endswith("physics-2")], "its last words: how many it sent"
    assert server.failures == 0


def test_in_lockstep_the_firmware_is_held_at_each_tick_until_its_agent_decided_on_it() -> None:
    """TickGate with a fabricated firmware (frames one at a time, each waiting for its answer, as
    SIM_JSON sends them) and a fabricated agent on the bus: the firmware never runs past the tick
    whose decision is not made, and each truth says where the vehicle is at that tick."""
    endpoint, rate, period = f"tcp/127.0.0.1:{free_port()}", 1200, 0.01  # 12 frames a tick
    with bus.open_session(endpoint, router=True) as router:
        keys = bus.Keys("ls1")
        truths = bus.Inbox(router, keys.vehicle(0, "truth"))
        states = bus.Publisher(router, keys.agent(0, "state"))
        record = BusRecord(endpoint, "ls1", 0, epoch_ns=0, lockstep=True)
        session = airborne_session()
        server = JsonServer(session, ("127.0.0.1", 0), record, TickGate(record, period, (5.0, -3.0)))
        answered: list[int] = []

        def firmware() -> None:
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
                sock.settimeout(2)  # held longer only once the test is over
                for n in range(200):
                    sock.sendto(servo_packet(rate, n, pwm_of(HOVER)), server.address)
                    try:
                        sock.recvfrom(4096)
                    except OSError:
                        return
                    answered.append(n)

        threads = [threading.Thread(target=server.serve), threading.Thread(target=firmware)]
        token = bus.declare_alive(router, keys, "agent", 0)
        try:
            for t in threads:
                t.start()
            for k in range(5):
                truth = truths.get(10.0)
                assert truth.time_ns == round(k * period * 1e9)
                assert len(answered) == 12 * k  # held at t_k: not a frame past it
                where = parse_json(truth.payload)["position"]
                assert where[0] == pytest.approx(5.0, abs=1e-6) and where[2] == pytest.approx(-10.0, abs=1e-3)
                states.put(truth.time_ns, b"{}")  # the agent decided on tick k
        finally:
            server.stop()
            for t in threads:
                t.join(15)
            token.undeclare()
            record.close()
            server.close()
    assert session.counts["frames"] >= 48


def test_the_grippers_release_pulse_drops_the_payload_and_nothing_else_does() -> None:
    session = airborne_session(mapping=ServoMapping(gripper=9))
    session.physics.set_payload(0.3)
    hover = list(pwm_of(HOVER))
    for n, gripper in enumerate((0, 1500, 1900, 1500)):  # no pulse, neutral, grab
        session.handle(servo_packet(RATE, n, tuple(hover[:8] + [gripper] + hover[9:])))
    assert float(session.physics.model.payload_kg[0, 0]) == 0.3 and session.physics.released_at_s is None
    session.handle(servo_packet(RATE, 4, tuple(hover[:8] + [1100] + hover[9:])))  # GRIP_RELEASE
    assert float(session.physics.model.payload_kg[0, 0]) == 0.0
    assert session.physics.released_at_s == pytest.approx(4 / RATE)


def test_the_truth_has_no_sensor_noise_and_the_answer_draws_it_once() -> None:
    noisy = VehicleParams(disturbances=Disturbances(position_noise_std=0.5, velocity_noise_std=0.2, seed=4))
    session = airborne_session(params=noisy)
    answer = orjson.loads(answered(session, servo_packet(RATE, 0, pwm_of(HOVER))))

    physics = session.physics
    assert session.answered is not None and answer["position"] == list(session.answered.position)
    assert physics.truth().position == tuple(physics.model.position_ned[0, 0].tolist())
    assert abs(session.answered.position[0] - physics.truth().position[0]) > 1e-6  # the noise, once
