"""What PX4's ``simulator_mavlink`` reads from a simulator: HIL_SENSOR and HIL_GPS, from the model.

``HilSensors`` turns the physics' truth (``ServoPhysics.truth``: body rates, specific force,
NED position and velocity, attitude) into the fields of the two messages, in PX4's units:

- **IMU** (every step): accelerometer (m/s^2, FRD, gravity included) and gyro (rad/s);
- **magnetometer** (every step): the field at home from the world magnetic model PX4 ships
  (``vehicles.firmware_physics.magnetic``), in gauss, rotated into the body frame;
- **barometer** (every step): the ISA pressure (hPa) and temperature (degC) at the altitude
  above mean sea level, and that pressure altitude;
- **GPS** (``gps_rate_hz``, 10 by default; PX4's own drivers give 5 to 10): WGS-84 position
  around home (``contracts.geo.Home``), NED velocity, course, a 3D fix.

Each sensor has white noise of its own standard deviation (``SensorNoise``), drawn from a
generator seeded by the run's seed, in ``contracts.portable``'s draws: the same numbers on every
CPU. The defaults are of the order of Gazebo Classic's Iris (its noise densities at 250 Hz).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from contracts import portable
from contracts.geo import Home
from vehicles.firmware_physics.magnetic import tables
from vehicles.firmware_physics.servo_physics import Sensors, Triple, ned_to_body

ACCEL, GYRO, MAG, BARO = 0b111, 0b111000, 0b111000000, 0b1101000000000
"""HIL_SENSOR's ``fields_updated`` bits of each sensor (PX4's ``SensorSource``; the barometer's are
absolute pressure, pressure altitude and temperature)."""
EVERY_STEP = ACCEL | GYRO | MAG | BARO
ISA_SEA_LEVEL_PA, ISA_SEA_LEVEL_K, ISA_LAPSE_K_PER_M = 101325.0, 288.15, 0.0065
ISA_EXPONENT = 5.255877
"""g M / (R L) of the International Standard Atmosphere's troposphere: p = p0 (T / T0)^5.2559."""
GPS_FIX_3D, GPS_SATELLITES = 3, 12
GPS_EPH_CM, GPS_EPV_CM = 50, 80
"""What the GPS reports of its own accuracy: 0.5 m horizontal, 0.8 m vertical (under PX4's
EKF2_REQ_EPH and EKF2_REQ_EPV of 3 and 5 m)."""
NOISE_SALT = 0x48494C
"""Mixed into the run's seed, so that these draws do not repeat the model's wind and noise."""


@dataclass(frozen=True)
class SensorNoise:
    """Each sensor's white noise, one standard deviation per axis."""

    accel_mps2: float = 0.03
    """Gazebo's Iris: 0.00186 m/s^2/sqrt(Hz) at 250 Hz."""
    gyro_rads: float = 0.003
    """Gazebo's Iris: 0.000187 rad/s/sqrt(Hz) at 250 Hz."""
    mag_gauss: float = 0.001
    baro_hpa: float = 0.01
    """About 0.08 m of altitude."""
    gps_m: float = 0.1
    gps_mps: float = 0.05

    def __post_init__(self) -> None:
        values = (self.accel_mps2, self.gyro_rads, self.mag_gauss, self.baro_hpa, self.gps_m, self.gps_mps)
        if not all(v >= 0 for v in values):
            raise ValueError("sensor noise must be >= 0")


QUIET = SensorNoise(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def isa(altitude_m: float) -> tuple[float, float]:
    """Pressure (Pa) and temperature (K) of the ISA troposphere at an altitude above mean sea level."""
    temperature = ISA_SEA_LEVEL_K - ISA_LAPSE_K_PER_M * altitude_m
    pressure = ISA_SEA_LEVEL_PA * portable.exp(ISA_EXPONENT * portable.log(temperature / ISA_SEA_LEVEL_K))
    return pressure, temperature


class HilSensors:
    """HIL_SENSOR and HIL_GPS fields of the model's state, homed at ``home``, noisy by ``noise``."""

    def __init__(self, home: Home, noise: SensorNoise, seed: int, gps_rate_hz: float = 10.0) -> None:
        if not 1.0 <= gps_rate_hz <= 50.0:
            raise ValueError(f"GPS rate {gps_rate_hz} Hz outside [1, 50]")
        self.home, self.noise, self.gps_period_s = home, noise, 1.0 / gps_rate_hz
        self.field_ned = tables().field_ned(home.lat_deg, home.lon_deg)
        """The Earth's field at home, north, east, down, gauss."""
        self._rng = np.random.default_rng([seed, NOISE_SALT])
        self._next_gps_s = 0.0

    def reset(self) -> None:
        self._next_gps_s = 0.0

    def _noisy(self, values: Triple, std: float) -> Triple:
        if std == 0.0:
            return values
        n = portable.standard_normal(self._rng, 3)
        return values[0] + std * float(n[0]), values[1] + std * float(n[1]), values[2] + std * float(n[2])

    def hil_sensor(self, s: Sensors, time_usec: int) -> dict:
        """HIL_SENSOR's fields for the state ``s`` at ``time_usec`` (PX4's clock): every sensor."""
        noise = self.noise
        accel = self._noisy(s.accel_body, noise.accel_mps2)
        gyro = self._noisy(s.gyro, noise.gyro_rads)
        mag = self._noisy(ned_to_body(self.field_ned, s.attitude), noise.mag_gauss)
        altitude = self.home.alt_m - s.position[2]
        pressure_pa, temperature_k = isa(altitude)
        pressure_hpa = pressure_pa / 100.0 + (noise.baro_hpa * float(portable.standard_normal(self._rng, 1)[0]))
        return {
            "time_usec": time_usec,
            "xacc": accel[0],
            "yacc": accel[1],
            "zacc": accel[2],
            "xgyro": gyro[0],
            "ygyro": gyro[1],
            "zgyro": gyro[2],
            "xmag": mag[0],
            "ymag": mag[1],
            "zmag": mag[2],
            "abs_pressure": pressure_hpa,
            "diff_pressure": 0.0,
            "pressure_alt": altitude,
            "temperature": temperature_k - 273.15,
            "fields_updated": EVERY_STEP,
            "id": 0,
        }

    def gps_due(self, time_s: float) -> bool:
        """Whether a GPS fix is due at physics time ``time_s`` (then the next is one period on)."""
        if time_s + 1e-9 < self._next_gps_s:
            return False
        self._next_gps_s += self.gps_period_s * (1 + int((time_s - self._next_gps_s) / self.gps_period_s))
        return True

    def hil_gps(self, s: Sensors, time_usec: int) -> dict:
        """HIL_GPS's fields for the state ``s``: a 3D fix around home."""
        north, east, down = self._noisy(s.position, self.noise.gps_m)
        vn, ve, vd = self._noisy(s.velocity, self.noise.gps_mps)
        lat, lon, alt = self.home.to_global(north, east, down)
        speed = portable.hypot(vn, ve)
        course = portable.atan2(ve, vn) * 180.0 / portable.PI % 360.0
        return {
            "time_usec": time_usec,
            "fix_type": GPS_FIX_3D,
            "lat": round(lat * 1e7),
            "lon": round(lon * 1e7),
            "alt": round(alt * 1000.0),
            "eph": GPS_EPH_CM,
            "epv": GPS_EPV_CM,
            "vel": min(round(speed * 100.0), 65534),
            "vn": _cm(vn),
            "ve": _cm(ve),
            "vd": _cm(vd),
            "cog": round(course * 100.0) % 36000 if speed > 0.1 else 65535,
            "satellites_visible": GPS_SATELLITES,
            "id": 0,
            "yaw": 0,
        }


def _cm(v: float) -> int:
    """m/s -> cm/s in an int16."""
    return max(-32767, min(32767, round(v * 100.0)))
