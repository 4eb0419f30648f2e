"""PX4's simulator interface (``simulator_mavlink``), served by the identified model.

``python -m vehicles --backend px4-hil`` (or ``swarm vehicle --backend px4-hil``) is the physics of
one PX4 SITL instance started with a simulator over MAVLink, as Gazebo Classic and jMAVSim are
(airframe ``10016_none_iris``, ``PX4_SIM_MODEL=none_iris``). The protocol
(``src/modules/simulation/simulator_mavlink`` in PX4):

- PX4 connects as a TCP client to 4560 + its instance and sends a HEARTBEAT;
- the simulator sends HIL_SENSOR (IMU, magnetometer, barometer), whose ``time_usec`` sets PX4's
  clock: in lockstep PX4's time advances only with it; and HIL_GPS (``hil_sensors``);
- PX4 answers each step with HIL_ACTUATOR_CONTROLS: its motor outputs, normalized 0 to 1
  (its ``pwm_out_sim`` scales PWM 1000-2000 to them), ``mode`` bit 128 armed, ``flags`` bit 0
  lockstep; the simulator steps by its own step and sends the next sensors.

Until PX4's first answer (it sends none while it boots) the physics steps at real time, as Gazebo
does; from then on, it waits for each step's answer. An answer is the HIL_ACTUATOR_CONTROLS whose
``time_usec`` is that of the sensors it answers. PX4's normalized outputs become the PWM that its
``pwm_out_sim`` had (1000 + 1000 x output), and ``ServoPhysics`` maps them through the rotor geometry
(``mixer.px4_frame``, from ``CA_ROTORi_*``) into the model's inputs with a linear thrust curve,
as PX4 assumes with ``THR_MDL_FAC`` = 0.

``HilSession`` decides what each message does, without a socket (tested on its own). A malformed
message, or outputs out of range or not finite, is refused and counted, and the process stays up.
A new connection is a restarted PX4: the vehicle starts over.
"""

from __future__ import annotations

import math
import socket
import sys
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from contracts.argv import ADDRESS, FLOAT, INT, STR, SWITCH, TRIPLE, Address, ArgvConfig, nested, option
from contracts.geo import Home
from vehicles.dynamics.model_params import VehicleParams
from vehicles.dynamics.options import DisturbanceOptions
from vehicles.firmware_physics.hil_sensors import QUIET, HilSensors, SensorNoise
from vehicles.firmware_physics.mixer import FRAMES, MotorCurve
from vehicles.firmware_physics.run_link import (
    BusRecord,
    PhysicsServer,
    RunLinkOptions,
    TickGate,
    read_config,
    serve_physics,
)
from vehicles.firmware_physics.servo_physics import Sensors, ServoMapping, ServoPhysics

PORT = 4560
"""The simulator's TCP port for PX4 instance 0; instance N connects to ``PORT + N``."""
RATE_HZ = 250
"""The simulator's step rate: PX4's SITL IMU rate (``IMU_INTEG_RATE`` 250, jMAVSim's ``-r 250``)."""
PWM_MIN, PWM_MAX = 1000, 2000
"""``pwm_out_sim``'s range, which PX4 scales to outputs 0 to 1."""
LINEAR = MotorCurve(pwm_min=PWM_MIN, pwm_max=PWM_MAX, spin_min=0.0, spin_max=1.0, expo=0.0)
"""PX4's thrust model with ``THR_MDL_FAC`` = 0: thrust proportional to the output."""
ARMED = 128
"""HIL_ACTUATOR_CONTROLS ``mode``: MAV_MODE_FLAG_SAFETY_ARMED."""
ANSWER_WAIT_S = 2.0
"""How long a step waits for PX4's answer once PX4 answers steps (its late answers are counted)."""
MAX_LAG_S = 0.5
"""Steps more than this behind real time are not made up."""
SYSTEM, COMPONENT = 1, 51
"""What the simulator's messages are sent as (PX4 reads them whatever the sender)."""


class HilSession:
    """The simulator's side of one PX4's ``simulator_mavlink`` link.

    Attributes:
        counts: ``steps``, ``answers``, ``stale`` (controls of an older step), ``late`` (a step
            that went on without its answer), ``gps``, ``restarts``, ``ignored <TYPE>`` per
            message type that needs no answer, and ``refused <reason>`` per refused message.
        answering: PX4 has answered a step: from now on each step waits for its answer.
        armed: PX4's last answer said it was armed.
    """

    def __init__(self, physics: ServoPhysics, sensors: HilSensors) -> None:
        self.physics, self.sensors = physics, sensors
        self.counts: Counter[str] = Counter()
        self.mav = mavlink.MAVLink(None, srcSystem=SYSTEM, srcComponent=COMPONENT)
        self.mav.robust_parsing = True
        self.last_count: int | None = None
        """Steps since the start (or the last restart); each step's sensors carry its time."""
        self.answered: Sensors | None = None
        self.sent_usec = 0
        """PX4's time of the sensors last sent: the answer to them carries it."""
        self.answering = False
        self.armed = False
        self.answer_received = False
        """The answer to the last sensors has come."""
        self._pwm = (PWM_MIN,) * physics.frame.count

    def restart(self) -> None:
        """A new connection: PX4 started again, and the vehicle with it."""
        if self.last_count is not None:
            self.counts["restarts"] += 1
        self.physics.reset()
        self.sensors.reset()
        self.mav = mavlink.MAVLink(None, srcSystem=SYSTEM, srcComponent=COMPONENT)
        self.mav.robust_parsing = True
        self.last_count, self.answered, self.sent_usec = None, None, 0
        self.answering = self.armed = self.answer_received = False
        self._pwm = (PWM_MIN,) * self.physics.frame.count

    def receive(self, data: bytes) -> None:
        """Bytes from PX4: each message in them taken (``take``)."""
        try:
            messages = self.mav.parse_buffer(data) or []
        except Exception as exc:  # pymavlink raises on some malformed input despite robust_parsing
            self.counts["refused frame"] += 1
            print(f"px4-hil: unparsable bytes: {exc!r}", file=sys.stderr)
            return
        for message in messages:
            self.take(message)

    def take(self, message: mavlink.MAVLink_message) -> None:
        """One message from PX4."""
        kind = message.get_type()
        if kind == "BAD_DATA":
            self.counts["refused frame"] += 1
        elif kind == "HIL_ACTUATOR_CONTROLS":
            self._controls(message)
        else:
            self.counts[f"ignored {kind}"] += 1

    def _controls(self, message: mavlink.MAVLink_message) -> None:
        controls = list(message.controls)
        motors = self.physics.frame.count
        if len(controls) < motors or not all(math.isfinite(c) for c in controls):
            self.counts["refused controls not finite"] += 1
            return
        if not all(0.0 <= c <= 1.0 for c in controls[:motors]) or not all(-1.0 <= c <= 1.0 for c in controls):
            self.counts["refused controls range"] += 1
            return
        if message.time_usec != self.sent_usec:
            self.counts["stale"] += 1
            return
        self._pwm = tuple(round(PWM_MIN + (PWM_MAX - PWM_MIN) * c) for c in controls[:motors])
        self.armed = bool(message.mode & ARMED)
        self.answering = self.answer_received = True
        self.counts["answers"] += 1

    def step(self) -> bytes:
        """Step the physics by one step with PX4's last outputs; the sensors of the new time (and a
        GPS fix when one is due), to send to PX4."""
        if self.last_count is not None and not self.answer_received:
            self.counts["late" if self.answering else "unanswered"] += 1
        self.physics.step(self._pwm)
        self.last_count = 0 if self.last_count is None else self.last_count + 1
        self.counts["steps"] += 1
        self.answered = truth = self.physics.truth()
        self.sent_usec = round(self.physics.time_s * 1e6)
        self.answer_received = False
        out = self.mav.hil_sensor_encode(**self.sensors.hil_sensor(truth, self.sent_usec)).pack(self.mav)
        if self.sensors.gps_due(self.physics.time_s):
            self.counts["gps"] += 1
            out += self.mav.hil_gps_encode(**self.sensors.hil_gps(truth, self.sent_usec)).pack(self.mav)
        return out


class HilServer(PhysicsServer):
    """A TCP socket that PX4 connects to, and the loop of its steps (``HilSession``); ``record``,
    when given, is told after each step (``BusRecord``); ``gate``, when given, holds PX4 at each
    tick of the run's clock (``TickGate``). Without a gate the steps keep to real time, as a
    simulator at a real-time factor of 1 does, unless ``free_run``: then as fast as PX4 answers."""

    def __init__(
        self,
        session: HilSession,
        bind: Address,
        record: BusRecord | None = None,
        gate: TickGate | None = None,
        free_run: bool = False,
    ) -> None:
        super().__init__(record, gate)
        self.session, self.free_run = session, free_run
        self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.listener.bind(bind)
        self.listener.listen(1)
        self.listener.settimeout(0.1)
        self.address = self.listener.getsockname()[:2]

    def close(self) -> None:
        self.listener.close()

    def serve(self, until: Callable[[], bool] = lambda: False) -> None:
        """Serve PX4's connections, one at a time, until ``stop()`` or ``until()``."""
        first = True
        while self._running and not until():
            try:
                conn, _ = self.listener.accept()
            except TimeoutError:
                continue
            except OSError:
                if not self._running:
                    return
                raise
            if not first:
                self.session.restart()
            first = False
            with conn:
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                self._connected(conn, until)

    def _connected(self, conn: socket.socket, until: Callable[[], bool]) -> None:
        """Steps with one PX4 until it disconnects, ``stop()`` or ``until()``."""
        session, period = self.session, 1.0 / self.session.physics.rate_hz
        due = time.monotonic()
        while self._running and not until():
            if self.gate is not None and self.gate.due(session.physics) and not self.gate.hold(session):
                self._running = False
                return
            try:
                conn.sendall(self._step())
            except OSError:
                return
            due += period
            if not self._answer(conn, due):
                return
            now = time.monotonic()
            if self._paced() and now < due:
                time.sleep(due - now)
            elif now > due + MAX_LAG_S:  # behind (a slow machine, a held gate): no burst to catch up
                due = now

    def _paced(self) -> bool:
        """Whether the steps keep to real time: without a gate, unless free-running; with one, while
        PX4 boots before its agent is there (``TickGate.started``)."""
        return not self.free_run if self.gate is None else not self.gate.started

    def _step(self) -> bytes:
        try:
            out = self.session.step()
            if self.record is not None:
                self.record.after_frame(self.session)
            return out
        except Exception as exc:  # a handler's bug must not stop the physics
            self.failures += 1
            print(f"px4-hil: step failed: {exc!r}", file=sys.stderr)
            return b""

    def _answer(self, conn: socket.socket, due: float) -> bool:
        """Read PX4 until the step's answer has come (once PX4 answers steps; at most
        ``ANSWER_WAIT_S``) or, before that, until the step's real time ``due``; False when PX4 hung up."""
        session = self.session
        deadline = time.monotonic() + ANSWER_WAIT_S
        while self._running:
            now = time.monotonic()
            if session.answer_received or (not session.answering and now >= due) or now >= deadline:
                return True
            wait = deadline - now if session.answering else due - now
            conn.settimeout(max(0.0, min(wait, 0.1)))
            try:
                data = conn.recv(65536)
            except TimeoutError:
                continue
            except OSError:
                return False
            if not data:
                return False
            try:
                session.receive(data)
            except Exception as exc:  # a handler's bug must not stop the physics
                self.failures += 1
                print(f"px4-hil: message failed: {exc!r}", file=sys.stderr)
        return False


@dataclass(frozen=True)
class Px4HilConfig(ArgvConfig):
    """The simulator of one PX4 SITL instance (``simulator_mavlink``) on the identified model."""

    PROG = "python -m vehicles --backend px4-hil"

    instance: int = option("--instance", "PX4 instance N (px4 -i N): listen on TCP 4560 + N", INT, default=0)
    bind: Address | None = option(
        "--bind", "HOST:PORT to listen on instead (default 127.0.0.1:4560+N)", ADDRESS, default=None
    )
    frame: str = option(
        "--frame", "rotor geometry: px4-iris (PX4's CA_ROTOR* of airframe 10016)", STR, default="px4-iris"
    )
    home: tuple[float, float, float] = option(
        "--home",
        "LAT,LON,ALT of the vehicle's start (deg, deg, m AMSL): GPS, barometer, magnetic field",
        TRIPLE,
        default=(Home().lat_deg, Home().lon_deg, Home().alt_m),
    )
    rate_hz: int = option("--rate", "simulator steps per second (PX4's IMU rate)", INT, default=RATE_HZ)
    gps_rate_hz: float = option("--gps-rate", "GPS fixes per second", FLOAT, default=10.0)
    quiet_sensors: bool = option(
        "--quiet-sensors", "no IMU, magnetometer, barometer or GPS noise", SWITCH, default=False
    )
    payload_kg: float = option("--payload", "payload mass at start, kg", FLOAT, default=0.0)
    disturbance: DisturbanceOptions = nested(DisturbanceOptions)
    duration_s: float | None = option("--duration", "stop after this many seconds of physics time", FLOAT, default=None)
    free_run: bool = option(
        "--free-run", "without --lockstep: step as fast as PX4 answers, not at real time", SWITCH, default=False
    )
    link: RunLinkOptions = nested(RunLinkOptions)
    exit_with_parent: bool = option(
        "--exit-with-parent", "get SIGTERM when the parent process dies", SWITCH, default=False
    )

    def __post_init__(self) -> None:
        if not 0 <= self.instance <= 250:
            raise ValueError(f"--instance must be in [0, 250], got {self.instance}")
        if not self.payload_kg >= 0:
            raise ValueError("--payload must be >= 0")
        if self.frame not in FRAMES or not self.frame.startswith("px4-"):
            raise ValueError(f"--frame {self.frame!r}: one of {', '.join(f for f in FRAMES if f.startswith('px4-'))}")
        if not 50 <= self.rate_hz <= 1000:
            raise ValueError(f"--rate {self.rate_hz}: 50 to 1000 steps per second")
        Home(*self.home)
        HilSensors(Home(*self.home), QUIET, 0, self.gps_rate_hz)

    @property
    def address(self) -> Address:
        return self.bind if self.bind is not None else ("127.0.0.1", PORT + self.instance)

    def session(self) -> HilSession:
        params = VehicleParams(disturbances=self.disturbance.disturbances)
        physics = ServoPhysics(params, ServoMapping(frame=self.frame, motor=LINEAR), rate_hz=self.rate_hz)
        physics.set_payload(self.payload_kg)
        noise = QUIET if self.quiet_sensors else SensorNoise()
        return HilSession(physics, HilSensors(Home(*self.home), noise, self.disturbance.seed, self.gps_rate_hz))


def main(argv: list[str]) -> int:
    config = read_config(Px4HilConfig, argv)
    if config is None:
        return 2
    session = config.session()
    return serve_physics(
        "px4-hil",
        session,
        config.link,
        lambda record, gate: HilServer(session, config.address, record, gate, config.free_run),
        lambda address: f"{config.frame} physics on tcp {address[0]}:{address[1]}",
        config.duration_s,
        boots_first=True,
    )
