"""Telemetry: the messages a vehicle streams, their default rates, and their builders."""

from __future__ import annotations

import math
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink

from contracts import portable
from contracts.geo import Home
from contracts.units import NS
from vehicles.autopilot.flight import Autopilot
from vehicles.autopilot.personas import Mode

M = mavlink
SENSORS = (
    M.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | M.MAV_SYS_STATUS_SENSOR_3D_MAG
    | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | M.MAV_SYS_STATUS_SENSOR_GPS
    | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | M.MAV_SYS_STATUS_SENSOR_BATTERY
    | M.MAV_SYS_STATUS_PREARM_CHECK
)
"""Sensors present and enabled; health clears GPS and PREARM_CHECK while they are not ready."""

DEFAULT_RATES_HZ: dict[int, float] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 10.0,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 0.0,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 1.0,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
    M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 2.0,
    M.MAVLINK_MSG_ID_VFR_HUD: 2.0,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: 0.5,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    M.MAVLINK_MSG_ID_FENCE_STATUS: 1.0,
}
"""Streamed messages and their rates at start; SET_MESSAGE_INTERVAL changes them."""

EPOCH_US = 1_767_225_600_000_000
"""SYSTEM_TIME's Unix time at boot (2026-01-01): fixed, so that lockstep runs are repeatable."""


class Schedule:
    """Next due time of every streamed message (simulated ns)."""

    def __init__(self, rates_hz: dict[int, float], now_ns: int = 0) -> None:
        self.intervals: dict[int, int] = {}
        self.due: dict[int, int] = {}
        for msg_id, hz in rates_hz.items():
            self.set_rate(msg_id, hz, now_ns)

    def set_rate(self, msg_id: int, hz: float, now_ns: int) -> None:
        if hz <= 0:
            self.intervals.pop(msg_id, None)
            self.due.pop(msg_id, None)
            return
        self.intervals[msg_id] = max(1, int(round(NS / hz)))
        self.due[msg_id] = now_ns

    def interval_us(self, msg_id: int) -> int:
        """MESSAGE_INTERVAL's value: microseconds, -1 when not streamed."""
        ns = self.intervals.get(msg_id)
        return -1 if ns is None else ns // 1000

    def pop_due(self, now_ns: int) -> list[int]:
        """Ids due at ``now_ns``, each rescheduled one interval later (no bursts after a stall)."""
        out = [m for m, t in self.due.items() if t <= now_ns]
        for m in out:
            nxt = self.due[m] + self.intervals[m]
            self.due[m] = nxt if nxt > now_ns else now_ns + self.intervals[m]
        return out

    def next_due_ns(self) -> int | None:
        return min(self.due.values()) if self.due else None


def euler_to_quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    cr, sr = portable.cos(roll / 2), portable.sin(roll / 2)
    cp, sp = portable.cos(pitch / 2), portable.sin(pitch / 2)
    cy, sy = portable.cos(yaw / 2), portable.sin(yaw / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


class Telemetry:
    """Builds each telemetry message from the autopilot's and the model's current state."""

    def __init__(self, mav: mavlink.MAVLink, autopilot: Autopilot, home: Home, uid: int) -> None:
        self.uid = uid
        self.mav = mav
        self.ap = autopilot
        self.home = home
        self._builders: dict[int, Callable[[], mavlink.MAVLink_message | None]] = {
            M.MAVLINK_MSG_ID_HEARTBEAT: self.heartbeat,
            M.MAVLINK_MSG_ID_SYS_STATUS: self.sys_status,
            M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self.extended_sys_state,
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self.global_position_int,
            M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self.local_position_ned,
            M.MAVLINK_MSG_ID_ATTITUDE: self.attitude,
            M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self.attitude_quaternion,
            M.MAVLINK_MSG_ID_GPS_RAW_INT: self.gps_raw_int,
            M.MAVLINK_MSG_ID_HOME_POSITION: self.home_position,
            M.MAVLINK_MSG_ID_BATTERY_STATUS: self.battery_status,
            M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: self.position_target,
            M.MAVLINK_MSG_ID_VFR_HUD: self.vfr_hud,
            M.MAVLINK_MSG_ID_SYSTEM_TIME: self.system_time,
            M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self.autopilot_version,
            M.MAVLINK_MSG_ID_FENCE_STATUS: self.fence_status,
        }
        self._state: dict | None = None
        self._last_global: mavlink.MAVLink_message | None = None

    def register(self, msg_id: int, builder: Callable[[], mavlink.MAVLink_message | None]) -> None:
        """Build ``msg_id`` with ``builder`` (a message whose state lives elsewhere: MISSION_CURRENT)."""
        self._builders[msg_id] = builder

    def supports(self, msg_id: int) -> bool:
        return msg_id in self._builders

    def build(self, msg_id: int) -> mavlink.MAVLink_message | None:
        """The message with id ``msg_id`` now, or None when the vehicle does not know it.

        HOME_POSITION and GPS fix wait for the estimator, as on a real vehicle.
        """
        if msg_id == M.MAVLINK_MSG_ID_HOME_POSITION and not self.ap.estimator_ready:
            return None
        builder = self._builders.get(msg_id)
        return builder() if builder else None

    def begin(self) -> dict:
        """Read the model once for the messages sent at this instant."""
        m = self.ap.model
        meas = m.measured()
        self._state = {
            "pos": meas["position_ned"],
            "vel": meas["velocity_ned"],
            "att": meas["attitude"],
            "rates": m.body_rates,
            "thrust": m.thrust,
        }
        return self._state

    @property
    def _s(self) -> dict:
        return self._state if self._state is not None else self.begin()

    def end(self) -> None:
        self._state = None

    def _global(self) -> tuple[float, float, float]:
        """The instant's position as (lat deg, lon deg, alt m AMSL), converted once for every
        message of the instant that reports it."""
        s = self._s
        if "global" not in s:
            s["global"] = self.home.to_global(*s["pos"])
        return s["global"]

    @property
    def _boot_ms(self) -> int:
        return (self.ap.now_ns // 1_000_000) & 0xFFFFFFFF

    # ------------------------------------------------------------------ builders
    def heartbeat(self) -> mavlink.MAVLink_message:
        ap = self.ap
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED
        if ap.mode is not Mode.OFFBOARD:
            base |= M.MAV_MODE_FLAG_AUTO_ENABLED
        if ap.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        if not ap.estimator_ready:
            status = M.MAV_STATE_BOOT
        else:
            status = M.MAV_STATE_ACTIVE if ap.armed else M.MAV_STATE_STANDBY
        return self.mav.heartbeat_encode(
            M.MAV_TYPE_QUADROTOR, ap.persona.autopilot, base, ap.persona.custom_mode(ap.mode), status
        )

    def sys_status(self) -> mavlink.MAVLink_message:
        ap = self.ap
        health = SENSORS
        if not ap.position_known:
            health &= ~M.MAV_SYS_STATUS_SENSOR_GPS
        if ap.prearm_failure() is not None and not ap.armed:
            health &= ~M.MAV_SYS_STATUS_PREARM_CHECK
        present = enabled = SENSORS
        if ap.failsafes.geofence.defined:
            present |= M.MAV_SYS_STATUS_GEOFENCE
        if ap.failsafes.enforced:
            enabled |= M.MAV_SYS_STATUS_GEOFENCE
        if ap.failsafes.breach is None:
            health |= M.MAV_SYS_STATUS_GEOFENCE  # healthy unless breached: as ArduPilot reports it
        pct = ap.battery_pct
        current_ca = 1000 if ap.armed else 50  # 10 A flying, 0.5 A idle, in cA
        return self.mav.sys_status_encode(
            present, enabled, health, 200, self._voltage_mv(pct), current_ca, int(pct), 0, 0, 0, 0, 0, 0
        )

    @staticmethod
    def _voltage_mv(pct: float) -> int:
        return int(4 * (3500 + 7 * pct))  # a 4S pack from 14.0 V empty to 16.8 V full

    def extended_sys_state(self) -> mavlink.MAVLink_message:
        return self.mav.extended_sys_state_encode(M.MAV_VTOL_STATE_MC, self.ap.landed_state)

    def global_position_int(self) -> mavlink.MAVLink_message | None:
        """The position estimate. Without GPS PX4 stops sending it; ArduPilot repeats the last
        (its dead reckoning is not modelled)."""
        if self.ap.gps_lost:
            return self._last_global if self.ap.persona.name == "ardupilot" else None
        self._last_global = self._global_position_int()
        return self._last_global

    def _global_position_int(self) -> mavlink.MAVLink_message:
        s = self._s
        pos, vel = s["pos"], s["vel"]
        lat, lon, alt = self._global()
        hdg = int(round(math.degrees(s["att"][2]) * 100)) % 36000
        return self.mav.global_position_int_encode(
            self._boot_ms,
            int(round(lat * 1e7)),
            int(round(lon * 1e7)),
            int(round(alt * 1000)),
            int(round(-pos[2] * 1000)),
            int(round(vel[0] * 100)),
            int(round(vel[1] * 100)),
            int(round(vel[2] * 100)),
            hdg,
        )

    def local_position_ned(self) -> mavlink.MAVLink_message | None:
        """Sent only while the position estimate is good (both firmwares)."""
        if self.ap.gps_lost:
            return None
        pos, vel = self._s["pos"], self._s["vel"]
        return self.mav.local_position_ned_encode(self._boot_ms, *map(float, pos), *map(float, vel))

    def attitude(self) -> mavlink.MAVLink_message:
        att, rates = self._s["att"], self._s["rates"]
        return self.mav.attitude_encode(self._boot_ms, *map(float, att), *map(float, rates))

    def attitude_quaternion(self) -> mavlink.MAVLink_message:
        att, rates = self._s["att"], self._s["rates"]
        q = euler_to_quaternion(*map(float, att))
        return self.mav.attitude_quaternion_encode(self._boot_ms, *q, *map(float, rates))

    def gps_raw_int(self) -> mavlink.MAVLink_message:
        s = self._s
        lat, lon, alt = self._global()
        ready = self.ap.position_known
        vel = s["vel"]
        cog = int(round(math.degrees(portable.atan2(float(vel[1]), float(vel[0]))) * 100)) % 36000
        return self.mav.gps_raw_int_encode(
            self.ap.now_ns // 1000,
            M.GPS_FIX_TYPE_3D_FIX if ready else M.GPS_FIX_TYPE_NO_FIX,
            int(round(lat * 1e7)),
            int(round(lon * 1e7)),
            int(round(alt * 1000)),
            80,
            120,
            int(round(portable.hypot(float(vel[0]), float(vel[1])) * 100)),
            cog,
            12 if ready else 0,
        )

    def home_position(self) -> mavlink.MAVLink_message:
        """Where the autopilot was armed (before the first arming, the vehicle's start)."""
        north, east = self.ap.home_ne
        lat, lon, alt = self.home.to_global(north, east, 0.0)
        return self.mav.home_position_encode(
            int(round(lat * 1e7)),
            int(round(lon * 1e7)),
            int(round(alt * 1000)),
            north,
            east,
            0.0,
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
            self.ap.now_ns // 1000,
        )

    def battery_status(self) -> mavlink.MAVLink_message:
        """The pack's charge and what it has given (the capacity parameter's share used)."""
        pct = self.ap.battery_pct
        cell = self._voltage_mv(pct) // 4
        voltages = [cell] * 4 + [65535] * 6
        consumed_mah = int(round(self.ap.settings.battery_capacity_mah * (100.0 - pct) / 100.0))
        return self.mav.battery_status_encode(
            0,
            M.MAV_BATTERY_FUNCTION_ALL,
            M.MAV_BATTERY_TYPE_LIPO,
            2500,
            voltages,
            1000 if self.ap.armed else 50,
            consumed_mah,
            -1,
            int(pct),
        )

    def position_target(self) -> mavlink.MAVLink_message:
        sp = self.ap.setpoint
        nan = math.nan
        if sp is None:
            return self.mav.position_target_local_ned_encode(self._boot_ms, M.MAV_FRAME_LOCAL_NED, 0xFFF, *([nan] * 11))
        pos = sp.position or (nan, nan, nan)
        vel = sp.velocity or (nan, nan, nan)
        yaw = nan if sp.yaw is None else sp.yaw
        rate = nan if sp.yaw_rate is None else sp.yaw_rate
        return self.mav.position_target_local_ned_encode(
            self._boot_ms, M.MAV_FRAME_LOCAL_NED, sp.type_mask, *pos, *vel, nan, nan, nan, yaw, rate
        )

    def vfr_hud(self) -> mavlink.MAVLink_message:
        s = self._s
        vel = s["vel"]
        speed = portable.hypot(float(vel[0]), float(vel[1]))
        heading = int(round(math.degrees(s["att"][2]))) % 360
        _, _, alt = self._global()
        throttle = int(min(100, max(0, 50 * s["thrust"])))
        return self.mav.vfr_hud_encode(speed, speed, heading, throttle, alt, float(-vel[2]))

    def system_time(self) -> mavlink.MAVLink_message:
        return self.mav.system_time_encode(EPOCH_US + self.ap.now_ns // 1000, self._boot_ms)

    def autopilot_version(self) -> mavlink.MAVLink_message:
        """The persona's firmware release (``Persona.firmware``); board, vendor and product 0, as
        both firmwares' SITL builds report them."""
        fw = self.ap.persona.firmware
        return self.mav.autopilot_version_encode(
            fw.capabilities, fw.sw_version, fw.sw_version, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, self.uid
        )

    def fence_status(self) -> mavlink.MAVLink_message | None:
        """FENCE_STATUS while a fence is enforced, ArduPilot's (None: not sent; PX4 sends none)."""
        fs = self.ap.failsafes
        if self.ap.persona.name != "ardupilot" or not fs.enforced:
            return None
        kind = M.FENCE_BREACH_NONE if fs.breach is None else fs.breach.value
        return self.mav.fence_status_encode(int(fs.breach is not None), fs.breach_count % 65536, kind, fs.breach_ms)

    def statustext(self, severity: int, text: str) -> mavlink.MAVLink_message:
        return self.mav.statustext_encode(severity, text.encode()[:50])
