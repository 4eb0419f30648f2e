"""The autopilot's settings: every behaviour a parameter of the persona's firmware drives."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class AutopilotSettings:
    """Autopilot behaviour. Each field is driven by a parameter of the persona's firmware
    (``vehicles.autopilot.param_tables`` names them); the defaults here are PX4's, and
    ``Persona.default_settings`` gives each persona its firmware's defaults."""

    takeoff_alt_m: float = 2.5
    """Default (PX4: least) takeoff height above home (PX4 MIS_TAKEOFF_ALT)."""
    takeoff_speed: float = 1.5
    """Climb rate of a takeoff, m/s (PX4 MPC_TKO_SPEED, ArduPilot WPNAV_SPEED_UP)."""
    land_speed: float = 0.7
    """Descent rate of a landing, m/s (PX4 MPC_LAND_SPEED, ArduPilot LAND_SPEED)."""
    land_alt1_m: float = 10.0
    """A landing descends at ``auto_descent`` above this height (PX4 MPC_LAND_ALT1, ArduPilot
    LAND_ALT_LOW) ..."""
    land_alt2_m: float = 5.0
    """... and at ``land_speed`` below this one, blending in between (PX4 MPC_LAND_ALT2; ArduPilot:
    the same height as ``land_alt1_m``)."""
    offboard_loss_s: float = 1.0
    """PX4: setpoint stream loss after which OFFBOARD is left for hold (COM_OF_LOSS_T)."""
    guided_timeout_s: float = 3.0
    """ArduPilot: GUIDED velocity control stops after this long without a setpoint (GUID_TIMEOUT)."""
    disarm_preflight_s: float = 10.0
    """Armed on the ground without taking off for this long -> disarm; <= 0 never
    (PX4 COM_DISARM_PRFLT, ArduPilot DISARM_DELAY)."""
    disarm_after_land_s: float = 2.0
    """Disarm this long after touching down in a landing; < 0 never (PX4 COM_DISARM_LAND;
    ArduPilot: at once)."""
    position_gain: float = 0.95
    """Position hold P gain, 1/s (PX4 MPC_XY_P, ArduPilot PSC_POSXY_P)."""
    altitude_gain: float = 1.0
    """Altitude hold P gain, 1/s (PX4 MPC_Z_P, ArduPilot PSC_POSZ_P)."""
    rtl_alt_m: float = 30.0
    """Height of a return to launch (PX4 RTL_RETURN_ALT, ArduPilot RTL_ALT); lower near home
    where PX4's cone allows it (``guidance.px4_return_height``)."""
    rtl_cone_angle_deg: int = 45
    """PX4 RTL_CONE_ANG: the half angle of the cone above home, within RTL_MIN_DIST, whose
    surface is the return height; 0 no cone."""
    rtl_min_dist_m: float = 10.0
    """PX4 RTL_MIN_DIST: the cone's radius, beyond which the return is at RTL_RETURN_ALT."""
    rtl_cone_slope: float = 3.0
    """ArduPilot RTL_CONE_SLOPE: near home the return climbs at most this many metres per metre
    of distance; below 0.5 no cone."""
    cruise_speed: float = 5.0
    """Horizontal speed of missions, returns and repositions, m/s (PX4 MPC_XY_CRUISE,
    ArduPilot WPNAV_SPEED)."""
    cruise_accel: float = 3.0
    """Horizontal acceleration of those, m/s^2 (PX4 MPC_ACC_HOR, ArduPilot WPNAV_ACCEL)."""
    auto_climb: float = 3.0
    """Climb rate of missions and returns, m/s (PX4 MPC_Z_V_AUTO_UP, ArduPilot WPNAV_SPEED_UP)."""
    auto_descent: float = 1.5
    """Descent rate of missions and returns, m/s (PX4 MPC_Z_V_AUTO_DN, ArduPilot WPNAV_SPEED_DN)."""
    acceptance_radius_m: float = 2.0
    """A waypoint whose own radius is 0 is reached within this (PX4 NAV_ACC_RAD, ArduPilot
    WPNAV_RADIUS)."""
    fence_enabled: bool = True
    """The geofence is enforced (ArduPilot FENCE_ENABLE; PX4 always, when one is defined)."""
    fence_types: int = 0b0111
    """Which fences apply, ArduPilot's FENCE_TYPE bits: 1 max altitude, 2 circle, 4 polygons."""
    fence_action: int = 2
    """What a breach does, in the persona's own numbers (PX4 GF_ACTION, ArduPilot FENCE_ACTION;
    ``Persona.fence_response`` reads them)."""
    fence_radius_m: float = 0.0
    """Circle about home; 0 none (PX4 GF_MAX_HOR_DIST, ArduPilot FENCE_RADIUS)."""
    fence_alt_max_m: float = 0.0
    """Ceiling above home; 0 none (PX4 GF_MAX_VER_DIST, ArduPilot FENCE_ALT_MAX)."""
    fence_margin_m: float = 2.0
    """ArduPilot FENCE_MARGIN: where its avoidance stops a vehicle inside the fence."""
    avoid_options: int = 3
    """ArduPilot AVOID_ENABLE bits: 1 stop at the fence (in GUIDED velocity control,
    ``guidance.avoid_circle_fence``), 2 proximity sensors (none here)."""
    auto_options: int = 0
    """ArduPilot AUTO_OPTIONS: bit 0 allows arming in AUTO, bit 1 starts its mission without
    MISSION_START (a pilot's throttle, here)."""
    gcs_loss_action: int = 0
    """What the ground station's silence does, in the persona's numbers (PX4 NAV_DLL_ACT,
    ArduPilot FS_GCS_ENABLE; ``Persona.gcs_loss_response``); 0 nothing."""
    gcs_timeout_s: float = 10.0
    """Silence of the ground station's heartbeat that is a loss (PX4 COM_DL_LOSS_T, ArduPilot
    FS_GCS_TIMEOUT)."""
    gcs_system_id: int = 255
    """ArduPilot MAV_GCS_SYSID (4.6: SYSID_MYGCS): the system whose heartbeats are the ground station's."""
    arming_check: int = 1
    """ArduPilot ARMING_CHECK: 1 all pre-arm checks, 0 none, else the bits of those that run."""
    estimator_ready_s: float = 1.0
    """Simulated time after boot until the position estimate (and home) is valid."""
    battery_endurance_s: float = 1200.0
    """Flight time from full to empty battery."""
    battery_capacity_mah: float = 5000.0
    """The pack's capacity (PX4 BAT1_CAPACITY, ArduPilot BATT_CAPACITY)."""
    battery_min_pct: float = 15.0
    """Arming is refused below this charge, and PX4's low-battery warning (PX4 BAT_LOW_THR)."""
    battery_critical_pct: float = 7.0
    """PX4's critical level (BAT_CRIT_THR), where COM_LOW_BAT_ACT acts."""
    battery_emergency_pct: float = 5.0
    """PX4's emergency level (BAT_EMERGEN_THR)."""
    battery_low_mah: float = 0.0
    """ArduPilot's low level, remaining mAh (BATT_LOW_MAH); 0: not watched."""
    battery_critical_mah: float = 0.0
    """ArduPilot's critical level, remaining mAh (BATT_CRT_MAH); 0: not watched."""
    battery_low_action: int = 3
    """PX4 COM_LOW_BAT_ACT (0 warn, 1 return, 2 land, 3 return, then land at the emergency level);
    ArduPilot BATT_FS_LOW_ACT (0 warn, 1 land, 2 RTL, 3 SmartRTL or RTL, 4 SmartRTL or land, 5
    terminate); ``Persona.battery_response``."""
    battery_critical_action: int = 0
    """ArduPilot BATT_FS_CRT_ACT (as BATT_FS_LOW_ACT)."""
    offboard_loss_action: int = 0
    """PX4 COM_OBL_RC_ACT, what follows an offboard loss (``Persona.offboard_loss_response``):
    0 position, 1 altitude, 2 manual (each needs RC: without one, land), 3 return, 4 land,
    5 hold, 6 terminate, 7 disarm."""
    failsafe_delay_s: float = 5.0
    """PX4 COM_FAIL_ACT_T: a failsafe holds this long before its action (a pilot may take over)."""
    ekf_action: int = 1
    """ArduPilot FS_EKF_ACTION when the position estimate goes bad: 1 land, 2 AltHold (taken as
    land: the model has no mode without position), 3 land even in stabilize."""


__all__ = ["AutopilotSettings"]
