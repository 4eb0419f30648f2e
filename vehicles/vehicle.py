"""The vehicle process: one emulated autopilot speaking MAVLink 2 over UDP.

Each loop iteration: wait until the next autopilot update or telemetry message is due (the
injected ``Clock`` decides how); handle every datagram that arrived meanwhile and re-plan;
advance the physics to now in whole internal steps (the reference held in between: zero-order
hold), update the autopilot when its period has come, and send what is due. All times are
simulated nanoseconds from boot.

The process does not wake for each datagram: on this kind of machine a wake-up costs more CPU
than the physics between two of them, so input waits for the next update (10 Hz by default:
at most 100 ms), as it would on an autopilot that polls its links.
"""

from __future__ import annotations

import math
import sys
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from contracts.faults import FaultPlan, ImpairedLink
from contracts.geo import Home
from contracts.units import NS
from vehicles.autopilot.commands import CommandHandler
from vehicles.autopilot.flight import UNSUPPORTED, Autopilot, AutopilotSettings, Reference
from vehicles.autopilot.missions import MissionServer
from vehicles.autopilot.param_server import ParamServer
from vehicles.autopilot.personas import persona
from vehicles.autopilot.setpoints import SetpointRefused, parse_setpoint
from vehicles.autopilot.telemetry import DEFAULT_RATES_HZ, Schedule, Telemetry
from vehicles.dynamics.model import Multirotor
from vehicles.dynamics.model_params import Disturbances, VehicleParams
from vehicles.dynamics.shared import ModelSlot
from vehicles.dynamics.single import Single
from vehicles.mavlink import signing
from vehicles.mavlink.link import PACK_BYTES, Address, MavlinkLink
from vehicles.mavlink.streams import StreamLink

M = mavlink
COMPONENT_ID = M.MAV_COMP_ID_AUTOPILOT1


class Clock(Protocol):
    """Where simulated time comes from in ``Vehicle.run``: the wall clock, or a test's manual
    clock. In a lockstep run the vehicle is clocked by its link instead (``vehicles.node``)."""

    def now_ns(self) -> int: ...

    def wait(self, until_ns: int) -> None:
        """Return when simulated time has reached ``until_ns``."""


class WallClock:
    """Simulated time = wall time since construction."""

    def __init__(self) -> None:
        self._t0 = time.monotonic_ns()

    def now_ns(self) -> int:
        return time.monotonic_ns() - self._t0

    def wait(self, until_ns: int) -> None:
        timeout = (until_ns - self.now_ns()) / NS
        if timeout > 0:
            time.sleep(timeout)


@dataclass(frozen=True)
class VehicleConfig:
    """One vehicle process. Ports default to PX4 SITL's: bind 14580+id, send to 14540+id, on the
    loopback interface unless ``bind_host`` says otherwise."""

    id: int = 0
    persona: str = "px4"
    bind_host: str = "127.0.0.1"
    bind_port: int | None = None
    target_host: str = "127.0.0.1"
    target_port: int | None = None
    home: Home = field(default_factory=Home)
    update_hz: float = 10.0
    """Autopilot rate: position control, mode logic, and when waiting input is handled.
    Telemetry is sent when due, at up to the physics rate (100 Hz)."""
    payload_kg: float = 0.0
    settings: AutopilotSettings | None = None
    """The autopilot's settings; None: the persona's firmware defaults."""
    params: tuple[tuple[str, float], ...] = ()
    """Parameters set at boot, in the persona's names and units (a parameter file's lines,
    ``vehicles.autopilot.param_files``), after ``settings``."""
    disturbances: Disturbances = field(default_factory=Disturbances)
    """Wind and sensor noise, off by default."""
    datagram_bytes: int = PACK_BYTES
    """Frames are packed into UDP datagrams up to this size (lockstep: all of a tick in one)."""
    tcp: Address | None = None
    """Also serve MAVLink on a TCP server here (as ArduPilot SITL serves tcp:5760); wall clock only."""
    serial: tuple[str, int] | None = None
    """Also speak MAVLink on this serial device at this baud rate; wall clock only."""
    signing_key: bytes | None = None
    """A MAVLink 2 signing key installed at boot (as on PX4's SD card): from the first frame on,
    only signed ones are taken (``vehicles.mavlink.signing``); None: signing off until a SETUP_SIGNING."""
    faults: FaultPlan = field(default_factory=FaultPlan)
    """Faults the scenario scripts in this vehicle (its link, GPS, battery), on simulated time."""
    exclusive: bool = False
    """Only the target (the vehicle's agent, with this vehicle's system id) talks to it; every
    other datagram or frame is refused and counted (``MavlinkLink``). Set in lockstep, where the
    agent's datagrams are the clock: nobody else may advance it or hear the telemetry."""

    def __post_init__(self) -> None:
        if not 0 <= self.id <= 253:
            raise ValueError(f"id must be in 0..253 (system id = id + 1), got {self.id}")
        persona(self.persona)
        if not 1.0 <= self.update_hz <= 100.0:
            raise ValueError(f"update_hz must be in [1, 100], got {self.update_hz}")
        if not (math.isfinite(self.payload_kg) and self.payload_kg >= 0):
            raise ValueError(f"payload_kg must be >= 0, got {self.payload_kg}")
        if self.exclusive and (self.tcp is not None or self.serial is not None):
            raise ValueError("TCP and serial links are for the wall clock (in lockstep only the agent talks)")

    @property
    def system_id(self) -> int:
        return self.id + 1

    @property
    def bind(self) -> Address:
        return self.bind_host, 14580 + self.id if self.bind_port is None else self.bind_port

    @property
    def target(self) -> Address:
        return self.target_host, 14540 + self.id if self.target_port is None else self.target_port


class Vehicle:
    """The vehicle process's state and its message handlers."""

    def __init__(
        self,
        config: VehicleConfig,
        clock: Clock | None = None,
        tap: Callable[[str, bytes], None] | None = None,
        model: Multirotor | ModelSlot | None = None,
    ) -> None:
        """``model``: the vehicle's own batch-of-one model by default; a ``ModelSlot`` when the
        vehicle shares one batch with the other vehicles of its process (``vehicles.dynamics.shared``)."""
        self.config = config
        self.clock = clock if clock is not None else WallClock()
        self.model = Single(model if model is not None else Multirotor(VehicleParams(disturbances=config.disturbances)))
        self.model.set_payload(config.payload_kg)
        kind = persona(config.persona)
        self.autopilot = Autopilot(self.model, kind, config.settings or kind.default_settings())
        self.link = MavlinkLink(
            config.system_id,
            COMPONENT_ID,
            config.bind,
            config.target,
            tap,
            config.datagram_bytes,
            config.system_id if config.exclusive else None,
        )
        self.streams = (
            StreamLink(config.system_id, COMPONENT_ID, config.tcp, config.serial)
            if config.tcp is not None or config.serial is not None
            else None
        )
        """MAVLink over TCP and a serial line beside the UDP link (the wall clock only)."""
        self.telemetry = Telemetry(self.link.mav, self.autopilot, config.home, uid=config.system_id)
        self.params = ParamServer(self, config.system_id, config.params)
        self.schedule = Schedule(DEFAULT_RATES_HZ)
        self.stopping = False
        self._physics_ns = 0
        self._dt_ns = int(round(self.model.params.dt * NS))
        self._update_ns = int(round(NS / config.update_hz))
        self._next_update_ns = 0
        self._reference = Reference(np.zeros(3), math.nan, 0.0)
        self._warned: dict[str, int] = {}
        self.handler_errors: dict[str, int] = {}
        """Messages whose handler raised, by type (see ``handle``)."""
        self._handlers: dict[str, Callable[[mavlink.MAVLink_message], None]] = {
            "COMMAND_LONG": self._on_command_long,
            "COMMAND_INT": self._on_command_int,
            "SET_POSITION_TARGET_LOCAL_NED": self._on_setpoint,
            "SET_MODE": self._on_set_mode,
            "HEARTBEAT": self._on_heartbeat,
            "TIMESYNC": self._on_timesync,
            "PING": self._on_ping,
            "SETUP_SIGNING": self._on_setup_signing,
        }
        self._handlers.update(self.params.handlers)
        self.missions = MissionServer(self)
        self._handlers.update(self.missions.handlers)
        self.telemetry.register(M.MAVLINK_MSG_ID_MISSION_CURRENT, self.missions.current_message)
        self.commands = CommandHandler(self)
        if config.signing_key is not None:
            signing.enable(self.link.mav, config.signing_key, signing.timestamp(0))
        self.faults = config.faults
        seed = f"{config.disturbances.seed}/vehicle/{config.id}/link"
        self._faulty_in = (
            ImpairedLink[mavlink.MAVLink_message](config.faults.link, seed + "/in") if config.faults.link else None
        )
        self._faulty_out = ImpairedLink[bytes](config.faults.link, seed + "/out") if config.faults.link else None
        """The MAVLink link's faults, each way: what the agent sends is recorded as sent, what
        the vehicle sends as it arrives (``contracts.faults``)."""
        self._battery_faults = sorted(config.faults.battery, key=lambda b: b.at_ns)

    # ------------------------------------------------------------------ loop
    def run(self, duration_s: float | None = None, after_step: Callable[[int], None] | None = None) -> None:
        """Serve until ``stop()`` (or a signal handler sets ``stopping``) or ``duration_s``;
        ``after_step(now_ns)`` is called after each iteration (e.g. to publish ground truth)."""
        end_ns = None if duration_s is None else int(duration_s * NS)
        try:
            while not self.stopping and (end_ns is None or self._physics_ns < end_ns):
                self.clock.wait(self.next_event_ns())
                now = self.clock.now_ns()
                received = self.link.receive(self.handle)
                if self.streams is not None:
                    received += self.streams.receive(self.handle)
                if received:
                    self.replan(now)
                self.step_to(now)
                self.flush()
                if after_step is not None:
                    after_step(now)
        finally:
            self.link.close()
            if self.streams is not None:
                self.streams.close()

    def send(self, msg: mavlink.MAVLink_message) -> None:
        """Queue ``msg`` on every link: UDP (through its faults, if any), and the streams if any
        (each with its own sequence)."""
        if self._faulty_out is None:
            self.link.send(msg)
        else:
            self._faulty_out.send(self._physics_ns, self.link.encode(msg))
            self._release_out()
        if self.streams is not None:
            self.streams.send(msg)

    def _release_out(self) -> None:
        if self._faulty_out is not None:
            for frame in self._faulty_out.arrived(self._physics_ns):
                self.link.send_frame(frame)

    def _play_faults(self) -> None:
        """The scripted faults at the physics' time: GPS, battery, and delayed frames due."""
        now = self._physics_ns
        self.autopilot.gps_lost = self.faults.gps_lost(now)
        while self._battery_faults and self._battery_faults[0].at_ns <= now:
            self.autopilot.drain_battery(100.0 * self._battery_faults.pop(0).remaining)
        if self._faulty_in is not None:
            for msg in self._faulty_in.arrived(now):
                self._dispatch(msg)
        self._release_out()

    def flush(self) -> None:
        self.link.flush()
        if self.streams is not None:
            self.streams.flush()

    @property
    def reference(self) -> Reference:
        """What the autopilot asks of the model now (held until the next update or input)."""
        return self._reference

    @property
    def dt_ns(self) -> int:
        """The model's internal step."""
        return self._dt_ns

    def stop(self) -> None:
        self.stopping = True

    def next_event_ns(self) -> int:
        """When the next autopilot update or telemetry message is due (simulated ns)."""
        due = self.schedule.next_due_ns()
        return self._next_update_ns if due is None else min(self._next_update_ns, due)

    def step_to(self, now_ns: int) -> None:
        """Advance physics to ``now_ns`` (whole internal steps), update the autopilot if its
        period has come, and send the telemetry that is due."""
        self._advance_to(now_ns)
        self.stepped_to(now_ns)

    def stepped_to(self, now_ns: int) -> None:
        """The physics is at ``now_ns`` (stepped here, or by the host of a shared model): update
        the autopilot if its period has come, and send the telemetry that is due."""
        self._physics_ns = now_ns
        if self.faults:
            self._play_faults()
        if now_ns >= self._next_update_ns:
            self._reference = self.autopilot.update(self._physics_ns)
            self.missions.poll()
            self._next_update_ns += self._update_ns
            if self._next_update_ns <= now_ns:  # fell behind: skip, do not burst
                self._next_update_ns = now_ns + self._update_ns
        self.send_due()

    def replan(self, now_ns: int) -> None:
        """After input (a setpoint, a command): the old reference holds until now, the new one
        from now on, without waiting for the next update."""
        self._advance_to(now_ns)
        if self.faults:
            self._play_faults()
        self._reference = self.autopilot.update(self._physics_ns)
        self.send_texts()

    def _advance_to(self, now_ns: int) -> None:
        steps = (now_ns - self._physics_ns) // self._dt_ns
        if steps > 0:
            self._advance(steps)

    def _advance(self, steps: int) -> None:
        m, ref = self.model, self._reference
        resting = not self.autopilot.armed and m.on_ground and m.thrust < 1e-9
        if not resting:
            m.step(ref.velocity_ned, ref.yaw_rate, ref.yaw, steps)
        self._physics_ns += steps * self._dt_ns

    def send_due(self) -> None:
        due = self.schedule.pop_due(self._physics_ns)
        if due:
            self.telemetry.begin()
            for msg_id in due:
                msg = self.telemetry.build(msg_id)
                if msg is not None:
                    self.send(msg)
            self.telemetry.end()
        self.params.send_burst()
        self.send_texts()

    def send_texts(self) -> None:
        """Send what the autopilot has announced since the last call."""
        ap = self.autopilot
        while ap.messages:
            severity, text = ap.messages.popleft()
            self.send(self.telemetry.statustext(severity, text))

    # ------------------------------------------------------------------ dispatch
    def handle(self, msg: mavlink.MAVLink_message) -> None:
        """Take one message from the link: at once, or through the link's faults."""
        if self._faulty_in is None:
            self._dispatch(msg)
        else:
            self._faulty_in.send(self._physics_ns, msg)
            for m in self._faulty_in.arrived(self._physics_ns):
                self._dispatch(m)

    def _dispatch(self, msg: mavlink.MAVLink_message) -> None:
        """Dispatch one message. A handler's failure is this vehicle's bug, never the sender's
        doing nor a reason to stop: it is counted (``handler_errors``), reported once per
        message type on stderr and as a STATUSTEXT, and a command gets COMMAND_ACK FAILED."""
        handler = self._handlers.get(msg.get_type())
        if handler is None or not self._addressed_to_us(msg):
            return
        try:
            handler(msg)
        except Exception as exc:  # noqa: BLE001 - any bug in any handler must not kill the vehicle
            self._handler_failed(msg, exc)
        self.send_texts()

    def _handler_failed(self, msg: mavlink.MAVLink_message, exc: Exception) -> None:
        kind = msg.get_type()
        self.handler_errors[kind] = self.handler_errors.get(kind, 0) + 1
        if self.handler_errors[kind] == 1:
            print(
                f"vehicle {self.config.id}: handling {kind} failed: {exc!r}\n"
                + "".join(traceback.format_exception(exc)),
                file=sys.stderr,
            )
        self.warn(f"internal error handling {kind}", M.MAV_SEVERITY_ERROR)
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            try:
                self.ack(msg, msg.command, M.MAV_RESULT_FAILED)
            except Exception:  # noqa: BLE001 - the ACK itself may be what fails
                self.handler_errors[kind] += 1

    def _addressed_to_us(self, msg: mavlink.MAVLink_message) -> bool:
        target = getattr(msg, "target_system", 0)
        component = getattr(msg, "target_component", 0)
        return target in (0, self.config.system_id) and component in (0, COMPONENT_ID)

    @property
    def home(self) -> Home:
        return self.config.home

    def warn(self, text: str, severity: int = M.MAV_SEVERITY_WARNING) -> None:
        """A STATUSTEXT, at most once a second per text (a flood of bad input stays quiet)."""
        now = self.autopilot.now_ns
        last = self._warned.get(text)
        if last is not None and now - last < NS:
            return
        if len(self._warned) >= 256:  # distinct bad input must not grow this without bound
            self._warned = {t: w for t, w in self._warned.items() if now - w < NS}
        self._warned[text] = now
        self.autopilot.say(severity, text)

    def ack(self, msg: mavlink.MAVLink_message, command: int, result: int) -> None:
        self.send(self.link.mav.command_ack_encode(command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))

    def _on_command_long(self, msg: mavlink.MAVLink_message) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._run_command(msg, params, frame=None)

    def _on_command_int(self, msg: mavlink.MAVLink_message) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
        self._run_command(msg, params, frame=msg.frame)

    def _run_command(self, msg: mavlink.MAVLink_message, params: tuple, frame: int | None) -> None:
        self.ack(msg, msg.command, self.commands.run(msg.command, params, msg, frame))
        for out in self.commands.after_ack():
            self.send(out)

    def _on_set_mode(self, msg: mavlink.MAVLink_message) -> None:
        if not msg.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            result = UNSUPPORTED
        else:
            mode = self.autopilot.persona.mode_from_custom_mode(msg.custom_mode)
            result = UNSUPPORTED if mode is None else self.autopilot.set_mode(mode)[0]
        self.ack(msg, M.MAVLINK_MSG_ID_SET_MODE, result)

    def _on_setpoint(self, msg: mavlink.MAVLink_message) -> None:
        ap = self.autopilot
        try:
            parsed = parse_setpoint(msg, ap.persona, ap.position, ap.yaw)
        except SetpointRefused as exc:
            self.warn(str(exc))
            return
        reason = ap.offer_setpoint(parsed)
        if reason:
            self.warn(reason, M.MAV_SEVERITY_INFO)

    def _on_heartbeat(self, msg: mavlink.MAVLink_message) -> None:
        ap = self.autopilot
        if ap.persona.is_gcs(msg, ap.settings):
            ap.failsafes.heard_gcs()

    # ------------------------------------------------------------------ time
    def _on_timesync(self, msg: mavlink.MAVLink_message) -> None:
        if msg.tc1 == 0:
            self.send(self.link.mav.timesync_encode(self.autopilot.now_ns, msg.ts1))

    def _on_setup_signing(self, msg: mavlink.MAVLink_message) -> None:
        """A ground station installs a key (all zeros: signing off). Once signing is on, an
        unsigned SETUP_SIGNING never gets here: only one signed with the current key does."""
        if msg.target_system != self.config.system_id:
            return
        key = bytes(msg.secret_key)
        if not any(key):
            signing.disable(self.link.mav)
            self.warn("Signing disabled", M.MAV_SEVERITY_INFO)
            return
        signing.enable(self.link.mav, key, max(signing.timestamp(self._physics_ns), int(msg.initial_timestamp)))
        self.warn("Signing enabled", M.MAV_SEVERITY_INFO)

    def _on_ping(self, msg: mavlink.MAVLink_message) -> None:
        if msg.target_system == 0:
            self.send(self.link.mav.ping_encode(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()))


__all__ = ["Clock", "Vehicle", "VehicleConfig", "WallClock"]
