"""The parameters each persona serves: its firmware's names, units, ranges and types.

Every entry drives a behaviour of the emulator (``vehicles.autopilot.settings``, the model's limits and
gains, the payload) or reports a fact of the model; a firmware parameter with nothing to drive
here is not served (docs/personas.md names the gaps). Ranges are the firmware's documented ones,
narrowed where the emulator's model has a smaller valid range (the note says so). Defaults are
the persona's settings at boot (``Persona.default_settings``) and the vehicle's own model: an
airframe's values, as a PX4 airframe file or an ArduPilot defaults file sets them.

``where`` names what a parameter reads and writes: ``settings.<field>``, ``limits.<field>`` or
``gains.<field>`` of the model, ``payload``, ``model.<path>`` (read-only identified facts), or
``identity.system_id`` (read-only: the vehicle's ``--id`` sets it). ``also`` lists further places
the same value drives (ArduPilot's WPNAV_SPEED is both the cruise speed and GUIDED's limit).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

M = mavlink
REAL32, INT8, INT16, INT32 = (
    M.MAV_PARAM_TYPE_REAL32,
    M.MAV_PARAM_TYPE_INT8,
    M.MAV_PARAM_TYPE_INT16,
    M.MAV_PARAM_TYPE_INT32,
)
DEG = 180.0 / math.pi
CM = 100.0
"""Scale of a centimetre (or cm/s) parameter over a value stored in metres."""


@dataclass(frozen=True)
class ParamSpec:
    name: str
    where: str
    lo: float = -math.inf
    hi: float = math.inf
    scale: float = 1.0
    """Parameter value = stored value * scale (centimetres for metres, degrees for radians)."""
    kind: int = REAL32
    """MAV_PARAM_TYPE of the firmware's parameter."""
    units: str = ""
    also: tuple[str, ...] = ()

    @property
    def writable(self) -> bool:
        return not self.where.startswith(("model.", "identity."))

    @property
    def integer(self) -> bool:
        return self.kind != REAL32


MODEL_SPECS: tuple[ParamSpec, ...] = (
    # The gains' ranges are where every loop keeps 2 dB and 10 deg of margin with the other gains
    # at their defaults (``python -m vehicles.dynamics.tuning`` derives them; tests/test_tuning.py checks
    # them); a set is also refused when the new combination would not keep those margins.
    ParamSpec("SIM_TILT_P", "gains.tilt_kp", 0.167, 1.51),
    ParamSpec("SIM_TILT_D", "gains.tilt_kd", 0.0457, 0.195, units="s"),
    ParamSpec("SIM_VXY_P", "gains.velocity_kp", 0.00555, 1.13),
    ParamSpec("SIM_VXY_TI", "gains.velocity_ti_s", 0.283, 129.0, units="s"),
    ParamSpec("SIM_VZ_P", "gains.climb_kp", 0.0178, 3.74),
    ParamSpec("SIM_VZ_TI", "gains.climb_ti_s", 0.0875, 38.1, units="s"),
    ParamSpec("SIM_PAYLOAD_KG", "payload", 0.0, 20.0, units="kg"),
    ParamSpec("SIM_MASS_KG", "model.mass_kg", units="kg"),
    ParamSpec("SIM_DT", "model.dt", units="s"),
    ParamSpec("SIM_ATT_K", "model.attitude.gain"),
    ParamSpec("SIM_ATT_TAU", "model.attitude.delay_s", units="s"),
    ParamSpec("SIM_ATT_TPROP", "model.attitude.propulsion_tc_s", units="s"),
    ParamSpec("SIM_ATT_TDRAG", "model.attitude.drag_tc_s", units="s"),
    ParamSpec("SIM_LAT_K", "model.lateral.gain"),
    ParamSpec("SIM_LAT_TAU", "model.lateral.delay_s", units="s"),
    ParamSpec("SIM_LAT_T", "model.lateral.drag_tc_s", units="s"),
    ParamSpec("SIM_VERT_T", "model.vertical.drag_tc_s", units="s"),
    ParamSpec("SIM_VERT_TMAX", "model.vertical.max_thrust"),
)
"""The identified model's own parameters, ``SIM_*`` in both personas (as SITL's are)."""

PX4_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("BAT1_CAPACITY", "settings.battery_capacity_mah", 1.0, 100000.0, units="mAh"),
    ParamSpec("BAT_CRIT_THR", "settings.battery_critical_pct", 0.05, 0.5, 0.01, units="norm"),
    ParamSpec("BAT_EMERGEN_THR", "settings.battery_emergency_pct", 0.03, 0.5, 0.01, units="norm"),
    ParamSpec("BAT_LOW_THR", "settings.battery_min_pct", 0.12, 0.5, 0.01, units="norm"),
    ParamSpec("COM_DISARM_LAND", "settings.disarm_after_land_s", -1.0, 20.0, units="s"),
    ParamSpec("COM_DL_LOSS_T", "settings.gcs_timeout_s", 5, 300, kind=INT32, units="s"),
    ParamSpec("COM_DISARM_PRFLT", "settings.disarm_preflight_s", -1.0, 20.0, units="s"),
    ParamSpec("COM_FAIL_ACT_T", "settings.failsafe_delay_s", 0.0, 25.0, units="s"),
    ParamSpec("COM_LOW_BAT_ACT", "settings.battery_low_action", 0, 3, kind=INT32),
    ParamSpec("COM_OBL_RC_ACT", "settings.offboard_loss_action", 0, 7, kind=INT32),
    ParamSpec("COM_OF_LOSS_T", "settings.offboard_loss_s", 0.0, 60.0, units="s"),
    ParamSpec("GF_ACTION", "settings.fence_action", 0, 5, kind=INT32),
    ParamSpec("GF_MAX_HOR_DIST", "settings.fence_radius_m", 0.0, 10000.0, units="m"),
    ParamSpec("GF_MAX_VER_DIST", "settings.fence_alt_max_m", 0.0, 10000.0, units="m"),
    ParamSpec("MAV_SYS_ID", "identity.system_id", 1, 250, kind=INT32),
    ParamSpec("MIS_TAKEOFF_ALT", "settings.takeoff_alt_m", 0.0, 80.0, units="m"),
    ParamSpec("MPC_ACC_HOR", "settings.cruise_accel", 2.0, 15.0, units="m/s^2"),
    ParamSpec("MPC_LAND_ALT1", "settings.land_alt1_m", 0.0, 122.0, units="m"),
    ParamSpec("MPC_LAND_ALT2", "settings.land_alt2_m", 0.0, 122.0, units="m"),
    ParamSpec("MPC_LAND_SPEED", "settings.land_speed", 0.6, 4.0, units="m/s"),
    ParamSpec("MPC_TILTMAX_AIR", "limits.max_tilt", 20.0, 60.0, DEG, units="deg"),  # model: <= 60
    ParamSpec("MPC_TKO_SPEED", "settings.takeoff_speed", 1.0, 5.0, units="m/s"),
    ParamSpec("MPC_XY_CRUISE", "settings.cruise_speed", 3.0, 20.0, units="m/s"),
    ParamSpec("MPC_XY_P", "settings.position_gain", 0.0, 2.0),
    ParamSpec("MPC_XY_VEL_MAX", "limits.max_speed", 0.0, 20.0, units="m/s"),
    ParamSpec("MPC_Z_P", "settings.altitude_gain", 0.0, 1.5),
    ParamSpec("MPC_Z_VEL_MAX_DN", "limits.max_descent", 0.5, 4.0, units="m/s"),
    ParamSpec("MPC_Z_VEL_MAX_UP", "limits.max_climb", 0.5, 8.0, units="m/s"),
    ParamSpec("MPC_Z_V_AUTO_DN", "settings.auto_descent", 0.5, 4.0, units="m/s"),
    ParamSpec("MPC_Z_V_AUTO_UP", "settings.auto_climb", 0.5, 8.0, units="m/s"),
    ParamSpec("NAV_ACC_RAD", "settings.acceptance_radius_m", 0.05, 200.0, units="m"),
    ParamSpec("NAV_DLL_ACT", "settings.gcs_loss_action", 0, 6, kind=INT32),
    ParamSpec("RTL_CONE_ANG", "settings.rtl_cone_angle_deg", 0, 90, kind=INT32, units="deg"),
    ParamSpec("RTL_MIN_DIST", "settings.rtl_min_dist_m", 0.5, 100.0, units="m"),
    ParamSpec("RTL_RETURN_ALT", "settings.rtl_alt_m", 0.0, 150.0, units="m"),
)
PX4_SPECS = tuple(sorted(PX4_SPECS + MODEL_SPECS, key=lambda s: s.name))
"""PX4 v1.16 names; PX4 lists its parameters sorted by name."""

ARDUPILOT_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("MAV_SYSID", "identity.system_id", 1, 255, kind=INT16),
    ParamSpec("MAV_GCS_SYSID", "settings.gcs_system_id", 1, 255, kind=INT16),
    ParamSpec("FS_GCS_ENABLE", "settings.gcs_loss_action", 0, 7, kind=INT8),
    ParamSpec("FS_GCS_TIMEOUT", "settings.gcs_timeout_s", 2.0, 120.0, units="s"),
    ParamSpec("ARMING_CHECK", "settings.arming_check", 0, 2**31 - 1, kind=INT32),
    ParamSpec("ANGLE_MAX", "limits.max_tilt", 1000, 6000, CM * DEG, INT16, "cdeg"),  # model: <= 60 deg
    ParamSpec("DISARM_DELAY", "settings.disarm_preflight_s", 0, 127, kind=INT8, units="s"),
    ParamSpec("GUID_TIMEOUT", "settings.guided_timeout_s", 0.1, 5.0, units="s"),
    ParamSpec("LAND_SPEED", "settings.land_speed", 30, 200, CM, INT16, "cm/s"),
    ParamSpec("LAND_ALT_LOW", "settings.land_alt1_m", 100, 10000, CM, INT16, "cm", also=("settings.land_alt2_m",)),
    ParamSpec("AUTO_OPTIONS", "settings.auto_options", 0, 2**31 - 1, kind=INT32),
    ParamSpec("RTL_ALT", "settings.rtl_alt_m", 200, 300000, CM, INT32, "cm"),
    ParamSpec("RTL_CONE_SLOPE", "settings.rtl_cone_slope", 0.0, 10.0),
    ParamSpec("WPNAV_SPEED", "settings.cruise_speed", 20.0, 2000.0, CM, units="cm/s", also=("limits.max_speed",)),
    ParamSpec("WPNAV_ACCEL", "settings.cruise_accel", 50.0, 500.0, CM, units="cm/s/s"),
    ParamSpec("WPNAV_RADIUS", "settings.acceptance_radius_m", 5.0, 1000.0, CM, units="cm"),
    ParamSpec(
        "WPNAV_SPEED_UP",
        "settings.auto_climb",
        10.0,
        1000.0,
        CM,
        units="cm/s",
        also=("settings.takeoff_speed", "limits.max_climb"),
    ),
    ParamSpec("WPNAV_SPEED_DN", "settings.auto_descent", 10.0, 500.0, CM, units="cm/s", also=("limits.max_descent",)),
    ParamSpec("PSC_POSXY_P", "settings.position_gain", 0.5, 2.0),
    ParamSpec("PSC_POSZ_P", "settings.altitude_gain", 1.0, 3.0),
    ParamSpec("FENCE_ENABLE", "settings.fence_enabled", 0, 1, kind=INT8),
    ParamSpec("FENCE_TYPE", "settings.fence_types", 0, 7, kind=INT8),  # no floor (bit 8)
    ParamSpec("FENCE_ACTION", "settings.fence_action", 0, 6, kind=INT8),
    ParamSpec("FENCE_ALT_MAX", "settings.fence_alt_max_m", 10.0, 1000.0, units="m"),
    ParamSpec("FENCE_RADIUS", "settings.fence_radius_m", 30.0, 10000.0, units="m"),
    ParamSpec("FENCE_MARGIN", "settings.fence_margin_m", 1.0, 10.0, units="m"),
    ParamSpec("AVOID_ENABLE", "settings.avoid_options", 0, 7, kind=INT8),
    ParamSpec("BATT_CAPACITY", "settings.battery_capacity_mah", 1, 1000000, kind=INT32, units="mAh"),
    ParamSpec("BATT_LOW_MAH", "settings.battery_low_mah", 0.0, 1000000.0, units="mAh"),
    ParamSpec("BATT_CRT_MAH", "settings.battery_critical_mah", 0.0, 1000000.0, units="mAh"),
    ParamSpec("BATT_FS_LOW_ACT", "settings.battery_low_action", 0, 5, kind=INT8),
    ParamSpec("BATT_FS_CRT_ACT", "settings.battery_critical_action", 0, 5, kind=INT8),
    ParamSpec("FS_EKF_ACTION", "settings.ekf_action", 1, 3, kind=INT8),
) + MODEL_SPECS
"""ArduCopter 4.6 names, in ArduPilot's own (unsorted) order."""

TABLES: dict[str, tuple[ParamSpec, ...]] = {"px4": PX4_SPECS, "ardupilot": ARDUPILOT_SPECS}


__all__ = ["ARDUPILOT_SPECS", "MODEL_SPECS", "PX4_SPECS", "TABLES", "ParamSpec"]
