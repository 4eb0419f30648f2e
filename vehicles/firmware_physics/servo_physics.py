"""The identified model driven by an autopilot's motor outputs: ArduPilot SITL's physics.

``vehicles.dynamics.model`` closes the model's loops with its own controllers. Here ArduCopter closes them:
each frame it sends one PWM per motor, and ``ServoPhysics.step`` turns them into the plant's
inputs and steps the same ``Multirotor`` (the same channels, delays, wind, ground and payload
physics as training and the emulator) by the frame's time step, open loop:

1. PWM -> each motor's thrust (``MotorCurve``, ArduPilot's own thrust curve undone);
2. thrusts -> collective thrust and roll, pitch and yaw efforts (``Frame.unmix``);
3. collective -> thrust / nominal hover (all motors at their most lift ``max_thrust`` times the
   weight); roll and pitch efforts -> attitude commands of the body axes, rotated by the heading
   onto the model's north and east tilt channels; yaw effort -> the yaw-rate reference;
4. one step of the plant, then the ground.

``sensors()`` is what ArduPilot's JSON backend reads back, in its conventions: NED position and
velocity, roll/pitch/yaw, body (FRD) rates in rad/s and the accelerometers' specific force in
the body frame, gravity included (``(0, 0, -g)`` at rest on level ground).

docs/vehicle-model.md ("ArduPilot's firmware on the identified model") says what this can and
cannot represent.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from contracts import portable
from vehicles.dynamics.channels import Ch, Lateral, Tilt, Vertical, Yaw
from vehicles.dynamics.model import Multirotor
from vehicles.dynamics.model_params import GRAVITY, VehicleParams
from vehicles.firmware_physics.mixer import FRAMES, Mix, MotorCurve

GRIPPER_RELEASE_BELOW_US = 1300
"""A gripper pulse of 900 us up to this releases the payload: between ArduPilot's GRIP_RELEASE
(1100 us) and GRIP_NEUTRAL (1500 us, where the servo rests at boot). No pulse (0) changes nothing."""
MAX_STEP_S = 0.05
"""The longest frame the physics takes (ArduPilot's SIM_RATE_HZ is 1200 by default for a copter);
a slower frame rate is refused, not stepped coarsely."""


@dataclass(frozen=True)
class ServoMapping:
    """How the mixer's outputs become the identified channels' inputs."""

    frame: str = "quad-x"
    """The motor layout (``vehicles.firmware_physics.mixer.FRAMES``): must be the firmware's FRAME_CLASS/TYPE."""
    motor: MotorCurve = field(default_factory=MotorCurve)
    """PWM -> thrust: must match the firmware's MOT_PWM_*, MOT_SPIN_* and MOT_THST_EXPO."""
    attitude_per_effort: float = 1.0
    """Attitude command (the identified tilt channel's input: steady rate ``K`` rad/s per unit)
    per unit of the mixer's roll or pitch effort. 1: the identified command is the normalized
    differential ESC command that the mixer's effort is."""
    yaw_rate_per_effort: float = 10.0
    """Yaw-rate reference of the model's yaw channel per unit of yaw effort, rad/s (*assumed*:
    neither source identifies yaw)."""
    gripper: int | None = None
    """The servo output (1-based) of ArduPilot's servo gripper (SERVOn_FUNCTION = 28), or None:
    while a payload is carried, a pulse below ``GRIPPER_RELEASE_BELOW_US`` releases it."""

    def __post_init__(self) -> None:
        if self.frame not in FRAMES:
            raise ValueError(f"unknown frame {self.frame!r}: one of {', '.join(FRAMES)}")
        if not (self.attitude_per_effort > 0 and self.yaw_rate_per_effort > 0):
            raise ValueError("attitude_per_effort and yaw_rate_per_effort must be > 0")
        if self.gripper is not None and not 1 <= self.gripper <= 32:
            raise ValueError(f"gripper output {self.gripper}: servo outputs are 1 to 32")


@dataclass(frozen=True)
class Sensors:
    """One frame of what the physics reports, in ArduPilot's conventions."""

    timestamp_s: float
    """Physics time since the start (or the last restart)."""
    gyro: tuple[float, float, float]
    """Body rates about x (forward), y (right), z (down), rad/s."""
    accel_body: tuple[float, float, float]
    """Specific force in the body frame, m/s^2, gravity included."""
    position: tuple[float, float, float]
    """NED from the start, m."""
    velocity: tuple[float, float, float]
    """NED, m/s."""
    attitude: tuple[float, float, float]
    """Roll, pitch, yaw, rad."""

    def as_json(self) -> dict:
        """The JSON backend's fields (``libraries/SITL/examples/JSON/readme.md``)."""
        return {
            "timestamp": self.timestamp_s,
            "imu": {"gyro": self.gyro, "accel_body": self.accel_body},
            "position": self.position,
            "velocity": self.velocity,
            "attitude": self.attitude,
        }


class ServoPhysics:
    """One vehicle of the identified model stepped by motor outputs.

    Args:
        params: the model; its ``dt`` is replaced by each frame's step.
        mapping: frame, motor curve and the efforts' scales.
        rate_hz: the first frame rate; ``step`` follows the firmware's.
    """

    def __init__(self, params: VehicleParams | None = None, mapping: ServoMapping | None = None, rate_hz: int = 1200):
        self.params = params if params is not None else VehicleParams()
        self.mapping = mapping if mapping is not None else ServoMapping()
        self.frame = FRAMES[self.mapping.frame]
        self.rate_hz = _checked_rate(rate_hz)
        self.model = Multirotor(replace(self.params, dt=1.0 / self.rate_hz))
        self._since_s, self._frames = 0.0, 0
        """Physics time is ``_since_s + _frames / rate_hz``: counted in frames since the last rate
        change, so that it does not drift by a rounding per frame."""
        self.commands = np.zeros((1, 1, Ch.COUNT))
        """(1, 1, 6) the plant's inputs of the last step."""
        self._velocity_before = (0.0, 0.0, 0.0)
        """NED velocity before the last step (the accelerometers feel the change)."""
        self.pwm: tuple[int, ...] = ()
        """The motors' outputs of the last frame, us."""
        self.mix = Mix(0.0, 0.0, 0.0, 0.0)
        """What the last frame's motors asked for."""
        self.released_at_s: float | None = None
        """Physics time at which the gripper released the payload, if it did."""

    def reset(self) -> None:
        """Back to the start: on the ground at the origin, time 0 (the firmware restarted)."""
        payload = self.model.payload_kg
        self.model = Multirotor(replace(self.params, dt=1.0 / self.rate_hz))
        self.model.set_payload(payload)
        self._since_s, self._frames = 0.0, 0
        self.commands = np.zeros((1, 1, Ch.COUNT))
        self._velocity_before = (0.0, 0.0, 0.0)

    def start(self, position_ned: tuple[float, float, float], yaw: float = 0.0, airborne: bool = False) -> None:
        """Put the vehicle at ``position_ned`` at rest, heading ``yaw`` (rad), on the ground or
        hovering in trim."""
        self.model.reset(
            position_ned=np.array(position_ned, dtype=np.float64).reshape(1, 1, 3),
            yaw=np.full((1, 1), yaw),
            airborne=airborne,
        )
        self.commands = np.zeros((1, 1, Ch.COUNT))
        self.commands[0, 0, Ch.VERT] = float(self.model.thrust[0, 0])
        self._velocity_before = (0.0, 0.0, 0.0)

    @property
    def time_s(self) -> float:
        """Physics time since the start (or the last restart), s."""
        return self._since_s + self._frames / self.rate_hz

    def set_payload(self, payload_kg: float) -> None:
        self.model.set_payload(payload_kg)

    def set_rate(self, rate_hz: int) -> None:
        """Step by ``1 / rate_hz`` from now on; the state, the wind's and the noise's generators
        carry over, and the inputs in the delay lines are taken as the last ones held."""
        rate = _checked_rate(rate_hz)
        if rate == self.rate_hz:
            return
        self.model = self.model.with_step(1.0 / rate, self.commands)
        self._since_s, self._frames = self.time_s, 0
        self.rate_hz = rate

    def step(self, pwm: Sequence[float]) -> None:
        """One frame: the motors' PWM (at least the frame's motor count; the rest are ignored)."""
        count = self.frame.count
        if len(pwm) < count:
            raise ValueError(f"{len(pwm)} outputs for the {count} motors of {self.frame.name}")
        self._watch_gripper(pwm)
        self.pwm = tuple(int(p) for p in pwm[:count])
        self.mix = mix = self.frame.unmix(self.mapping.motor.thrust([float(p) for p in self.pwm]))
        x = self.model.plant.state[0, 0]
        self._velocity_before = (
            float(x[Lateral.VEL, Ch.LAT_N]),
            float(x[Lateral.VEL, Ch.LAT_E]),
            -float(x[Vertical.VEL, Ch.VERT]),
        )
        self._commands(mix, x)
        self.model.step_open_loop(self.commands)
        self._frames += 1

    def _watch_gripper(self, pwm: Sequence[float]) -> None:
        """Release the payload when the gripper's output says so (takes effect at this step)."""
        g = self.mapping.gripper
        if g is None or g > len(pwm) or not 900 <= pwm[g - 1] < GRIPPER_RELEASE_BELOW_US:
            return
        if float(self.model.payload_kg[0, 0]) > 0.0:
            self.model.set_payload(0.0)
            self.released_at_s = self.time_s

    def _commands(self, mix: Mix, x: np.ndarray) -> None:
        """The plant's inputs (``commands``) for the motors' ``mix``, the state ``x`` (3, 6) before the step."""
        m = self.mapping
        roll, pitch = mix.roll * m.attitude_per_effort, mix.pitch * m.attitude_per_effort
        yaw = float(x[Yaw.ANGLE, Ch.YAW])
        c, s = portable.cos(yaw), portable.sin(yaw)
        u = self.commands[0, 0]
        # body roll (right) and pitch (nose up) onto the north and east tilts (Multirotor._to_body inverted)
        u[Ch.TILT_N] = -s * roll - c * pitch
        u[Ch.TILT_E] = c * roll - s * pitch
        u[Ch.LAT] = x[Tilt.ANGLE, Ch.TILT]
        u[Ch.VERT] = mix.throttle * self.params.vertical.max_thrust
        u[Ch.YAW] = mix.yaw * m.yaw_rate_per_effort

    @property
    def armed(self) -> bool:
        """Whether any motor gets more than MOT_PWM_MIN (ArduPilot's output while disarmed)."""
        return any(p > self.mapping.motor.pwm_min for p in self.pwm)

    def sensors(self) -> Sensors:
        """What the firmware's JSON backend reads: ``truth`` with the configured sensor noise on
        position, velocity and attitude (each call draws the noise anew)."""
        true = self.truth()
        if not self.params.disturbances.noise_enabled:
            return true
        position, velocity, attitude = self._measured(true.position, true.velocity, true.attitude)
        return replace(true, position=position, velocity=velocity, attitude=attitude)

    def truth(self) -> Sensors:
        """The state as it is, without sensor noise.

        Read from the plant's state in scalars (a frame comes 1200 times a second): the same
        arithmetic as ``Multirotor.attitude``, ``body_rates`` and ``acceleration_ned``, and the same
        bits (``contracts.portable``'s scalar and array functions agree bit for bit)."""
        x = self.model.plant.state[0, 0].tolist()
        yaw = (x[Yaw.ANGLE][Ch.YAW] + portable.PI) % (2.0 * portable.PI) - portable.PI
        c, s = portable.cos(yaw), portable.sin(yaw)
        tilt_n, tilt_e = x[Tilt.ANGLE][Ch.TILT_N], x[Tilt.ANGLE][Ch.TILT_E]
        rate_n, rate_e = x[Tilt.RATE][Ch.TILT_N], x[Tilt.RATE][Ch.TILT_E]
        attitude = (-s * tilt_n + c * tilt_e, -(c * tilt_n + s * tilt_e), yaw)
        gyro = (-s * rate_n + c * rate_e, -(c * rate_n + s * rate_e), x[Yaw.RATE][Ch.YAW])
        position = (x[Lateral.POS][Ch.LAT_N], x[Lateral.POS][Ch.LAT_E], -x[Vertical.ALT][Ch.VERT])
        velocity = (x[Lateral.VEL][Ch.LAT_N], x[Lateral.VEL][Ch.LAT_E], -x[Vertical.VEL][Ch.VERT])
        h = 1.0 / self.rate_hz
        before = self._velocity_before
        acceleration = tuple((v - b) / h for v, b in zip(velocity, before))
        accel = ned_to_body((acceleration[0], acceleration[1], acceleration[2] - GRAVITY), attitude)
        return Sensors(self.time_s, gyro, accel, position, velocity, attitude)

    def _measured(self, *true: Triple) -> tuple[Triple, Triple, Triple]:
        """Position, velocity and attitude with the configured sensor noise (``Multirotor.add_noise``)."""
        keys = ("position_ned", "velocity_ned", "attitude")
        noisy = self.model.add_noise({k: np.array(v).reshape(1, 1, 3) for k, v in zip(keys, true)})
        p, v, a = (_triple(noisy[k][0, 0]) for k in keys)
        return p, v, a


Triple = tuple[float, float, float]


def ned_to_body(v: Triple, attitude: Triple) -> Triple:
    """The NED vector ``v`` in the body frame of roll, pitch, yaw ``attitude``: the transpose of
    ``Rz(yaw) Ry(pitch) Rx(roll)``, in a fixed order of plain operations."""
    cr, cp, cy = (portable.cos(a) for a in attitude)
    sr, sp, sy = (portable.sin(a) for a in attitude)
    n, e, d = v
    forward = cp * cy * n + cp * sy * e - sp * d
    right = (sr * sp * cy - cr * sy) * n + (sr * sp * sy + cr * cy) * e + sr * cp * d
    down = (cr * sp * cy + sr * sy) * n + (cr * sp * sy - sr * cy) * e + cr * cp * d
    return forward, right, down


def _triple(v: np.ndarray) -> Triple:
    return float(v[0]), float(v[1]), float(v[2])


def _checked_rate(rate_hz: int) -> int:
    if rate_hz * MAX_STEP_S < 1.0:
        raise ValueError(f"frame rate {rate_hz} Hz: the physics steps at {1 / MAX_STEP_S:g} Hz or faster")
    return int(rate_hz)
