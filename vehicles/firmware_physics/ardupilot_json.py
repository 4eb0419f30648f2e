"""ArduPilot SITL's JSON physics interface, served by the identified model.

``python -m vehicles --backend ardupilot-json`` (or ``swarm vehicle --backend ardupilot-json``)
is the physics of one ``arducopter --model JSON`` instance. The protocol
(``libraries/SITL/examples/JSON/readme.md`` in ArduPilot):

- each frame the firmware sends one binary servo packet to UDP port 9002 (+ 10 per instance),
  little-endian ``uint16 magic, uint16 frame_rate, uint32 frame_count, uint16 pwm[N]``: N = 16
  with magic 18458, or 32 with magic 29569 (``SERVO_32_ENABLE``);
- the physics steps by ``1 / frame_rate`` and answers the sender with one JSON line (a newline
  before and after): timestamp, IMU, position, velocity, attitude (``ServoPhysics.sensors``);
- the firmware waits for that answer before its next frame: it runs in lockstep with the physics.

``JsonSession`` decides what each datagram does, without a socket (tested on its own):
a frame count that repeats is the firmware sending its frame again because no answer came for
a second of wall time (``JSON::recv_fdm``), so the last answer is sent again without a step (on the
wall clock; in lockstep the answer was sent and is on its way, so the repeat is dropped: a second
answer would be a frame of its own to the firmware, see ``JsonSession.answer_once``); one that
goes back is a restarted firmware, so the vehicle starts over; one that skips counts the frames
lost and steps once. A malformed datagram is refused and counted, and the process stays up.
"""

from __future__ import annotations

import socket
import struct
import sys
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

import orjson

from contracts.argv import ADDRESS, FLOAT, INT, STR, SWITCH, Address, ArgvConfig, nested, option
from vehicles.dynamics.model_params import VehicleParams
from vehicles.dynamics.options import DisturbanceOptions
from vehicles.firmware_physics.mixer import FRAMES
from vehicles.firmware_physics.run_link import (
    BusRecord,
    PhysicsServer,
    RunLinkOptions,
    TickGate,
    read_config,
    serve_physics,
)
from vehicles.firmware_physics.servo_physics import MAX_STEP_S, Sensors, ServoMapping, ServoPhysics

MAGIC_16, MAGIC_32 = 18458, 29569
"""The servo packet's first field: 16 outputs, or 32 (``SERVO_32_ENABLE = 1``)."""
PACKETS = {MAGIC_16: struct.Struct("<HHI16H"), MAGIC_32: struct.Struct("<HHI32H")}
PORT = 9002
"""The physics' port for SITL instance 0; instance N uses ``PORT + 10 N``."""
MAX_RATE_HZ = 10_000
"""The fastest frame rate taken (SIM_RATE_HZ; 1200 Hz by default for a copter)."""


class PacketError(ValueError):
    """A datagram that is not a servo packet: ``reason`` is one of ``short``, ``magic``, ``size``
    and ``rate`` (the key it is counted under), the message says the rest."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


@dataclass(frozen=True)
class ServoPacket:
    frame_rate_hz: int
    frame_count: int
    pwm: tuple[int, ...]
    """16 or 32 outputs, us."""


def parse_servo_packet(data: bytes) -> ServoPacket:
    """The packet in ``data``; ``PacketError`` (saying why) when it is not one."""
    if len(data) < 2:
        raise PacketError("short", f"{len(data)} bytes: too short for a servo packet")
    magic = int.from_bytes(data[:2], "little")
    layout = PACKETS.get(magic)
    if layout is None:
        raise PacketError("magic", f"magic {magic}: not {MAGIC_16} (16 outputs) or {MAGIC_32} (32 outputs)")
    if len(data) != layout.size:
        raise PacketError("size", f"magic {magic} packet of {len(data)} bytes, expected {layout.size}")
    _, rate, count, *pwm = layout.unpack(data)
    if not 1 / MAX_STEP_S <= rate <= MAX_RATE_HZ:
        raise PacketError("rate", f"frame rate {rate} Hz outside [{1 / MAX_STEP_S:g}, {MAX_RATE_HZ}]")
    return ServoPacket(rate, count, tuple(pwm))


def servo_packet(frame_rate_hz: int, frame_count: int, pwm: tuple[int, ...]) -> bytes:
    """The firmware's packet (16 or 32 outputs): for tests, benchmarks and tools."""
    magic = MAGIC_16 if len(pwm) == 16 else MAGIC_32
    return PACKETS[magic].pack(magic, frame_rate_hz, frame_count, *pwm)


def sensor_line(sensors: Sensors) -> bytes:
    """The answer to a frame: the JSON object between newlines, as the firmware's parser wants."""
    return b"\n" + orjson.dumps(sensors.as_json()) + b"\n"


class JsonSession:
    """The physics' side of one firmware's frames.

    Attributes:
        counts: ``frames`` stepped, ``resent`` (answered again, or dropped with ``answer_once``),
            ``lost`` (frames skipped), ``restarts``, ``rate_changes``, and ``refused <reason>`` per
            malformed datagram (``PacketError.reason``).
        answer_once: answer each frame once, and drop the firmware's repeats of a frame already
            answered (lockstep). The firmware repeats a frame after a second of wall time without
            an answer, so a repeat depends on the machine's speed; a second answer to it is a frame
            of its own to the firmware (its frame counter moves on, its timers and drivers run
            once more at the same time, drawing its sensor noise again), so a re-run would differ.
    """

    def __init__(self, physics: ServoPhysics, answer_once: bool = False) -> None:
        self.physics = physics
        self.answer_once = answer_once
        self.counts: Counter[str] = Counter()
        self.last_count: int | None = None
        self.answered: Sensors | None = None
        """What the last answer said (the recording takes it from here: the noise is drawn once)."""
        self._answer = b""

    def handle(self, data: bytes) -> bytes | None:
        """The answer to one datagram, or None for a refused one (or a repeat, ``answer_once``)."""
        try:
            packet = parse_servo_packet(data)
        except PacketError as exc:
            self.counts[f"refused {exc.reason}"] += 1
            return None
        return self.frame(packet)

    def frame(self, packet: ServoPacket) -> bytes | None:
        last = self.last_count
        if last is not None and packet.frame_count == last:
            self.counts["resent"] += 1
            return None if self.answer_once else self._answer
        if last is not None and packet.frame_count < last:
            self.counts["restarts"] += 1
            self.physics.reset()
        elif last is not None and packet.frame_count > last + 1:
            self.counts["lost"] += packet.frame_count - last - 1
        if packet.frame_rate_hz != self.physics.rate_hz:
            self.counts["rate_changes"] += last is not None
            self.physics.set_rate(packet.frame_rate_hz)
        self.physics.step(packet.pwm)
        self.counts["frames"] += 1
        self.last_count = packet.frame_count
        self.answered = self.physics.sensors()
        self._answer = sensor_line(self.answered)
        return self._answer


class JsonServer(PhysicsServer):
    """A UDP socket that answers one firmware's servo packets (``JsonSession``); ``record``, when
    given, is told after each frame (``BusRecord``); ``gate``, when given, holds the firmware at
    each tick of the run's clock (``TickGate``)."""

    def __init__(
        self, session: JsonSession, bind: Address, record: BusRecord | None = None, gate: TickGate | None = None
    ) -> None:
        super().__init__(record, gate)
        self.session = session
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(bind)
        self.sock.settimeout(0.1)
        self.address = self.sock.getsockname()[:2]

    def close(self) -> None:
        self.sock.close()

    def serve(self, until: Callable[[], bool] = lambda: False) -> None:
        """Answer datagrams until ``stop()`` or ``until()`` (checked at least every 0.1 s)."""
        while self._running and not until():
            try:
                data, sender = self.sock.recvfrom(4096)
            except TimeoutError:
                continue
            except OSError:
                if not self._running:
                    return
                raise
            if self.gate is not None and self.gate.due(self.session.physics) and self._new_frame(data):
                held = self._held(data)
                if held is None:
                    return
                data = held
            self.answer(data, sender)

    def _new_frame(self, data: bytes) -> bool:
        try:
            return parse_servo_packet(data).frame_count != self.session.last_count
        except PacketError:
            return False

    def _held(self, data: bytes) -> bytes | None:
        """The frame to answer once the gate opens (the firmware's newest, when it sent its frame
        again while it waited), or None when the gate gave up."""
        assert self.gate is not None
        if not self.gate.hold(self.session):
            self._running = False
            return None
        self.sock.setblocking(False)
        try:
            while True:  # the frames sent again while held: only the newest counts
                newer, _ = self.sock.recvfrom(4096)
                self.session.counts["resent while held"] += 1
                data = newer
        except (BlockingIOError, OSError):
            pass
        finally:
            self.sock.settimeout(0.1)
        return data

    def answer(self, data: bytes, sender: Address) -> None:
        try:
            reply = self.session.handle(data)
            if reply is not None:
                self.sock.sendto(reply, sender)
                if self.record is not None:
                    self.record.after_frame(self.session)
        except Exception as exc:  # a handler's bug must not stop the physics
            self.failures += 1
            print(f"ardupilot-json: frame failed: {exc!r}", file=sys.stderr)


@dataclass(frozen=True)
class JsonBackendConfig(ArgvConfig):
    """The physics of one ArduPilot SITL instance (``arducopter --model JSON``) on the identified model."""

    PROG = "python -m vehicles --backend ardupilot-json"

    instance: int = option("--instance", "SITL instance N (-I N): listen on UDP 9002 + 10 N", INT, default=0)
    bind: Address | None = option(
        "--bind", "HOST:PORT to listen on instead (default 127.0.0.1:9002+10N)", ADDRESS, default=None
    )
    gripper: int | None = option(
        "--gripper",
        "the servo output (1-based) of the firmware's gripper (SERVOn_FUNCTION 28): its release drops the payload",
        INT,
        default=None,
    )
    frame: str = option(
        "--frame", f"motor layout, as FRAME_CLASS/FRAME_TYPE: {', '.join(FRAMES)}", STR, default="quad-x"
    )
    payload_kg: float = option("--payload", "payload mass at start, kg", FLOAT, default=0.0)
    disturbance: DisturbanceOptions = nested(DisturbanceOptions)
    duration_s: float | None = option("--duration", "stop after this many seconds of physics time", FLOAT, default=None)
    link: RunLinkOptions = nested(RunLinkOptions)
    exit_with_parent: bool = option(
        "--exit-with-parent", "get SIGTERM when the parent process dies", SWITCH, default=False
    )

    def __post_init__(self) -> None:
        if not 0 <= self.instance <= 250:
            raise ValueError(f"--instance must be in [0, 250], got {self.instance}")
        if not self.payload_kg >= 0:
            raise ValueError("--payload must be >= 0")
        ServoMapping(frame=self.frame, gripper=self.gripper)

    @property
    def address(self) -> Address:
        return self.bind if self.bind is not None else ("127.0.0.1", PORT + 10 * self.instance)

    def physics(self) -> ServoPhysics:
        params = VehicleParams(disturbances=self.disturbance.disturbances)
        physics = ServoPhysics(params, ServoMapping(frame=self.frame, gripper=self.gripper))
        physics.set_payload(self.payload_kg)
        return physics


def main(argv: list[str]) -> int:
    config = read_config(JsonBackendConfig, argv)
    if config is None:
        return 2
    session = JsonSession(config.physics(), answer_once=config.link.lockstep_s is not None)
    return serve_physics(
        "ardupilot-json",
        session,
        config.link,
        lambda record, gate: JsonServer(session, config.address, record, gate),
        lambda address: f"{config.frame} physics on udp {address[0]}:{address[1]}",
        config.duration_s,
    )
