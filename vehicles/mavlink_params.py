"""The parameter protocol's table: what PARAM_REQUEST_LIST lists and PARAM_SET changes.

Names follow PX4 where PX4 has the parameter (both personas use them); the model's own
parameters are ``SIM_*``. Identified plant parameters are read-only: changing a delay or a
time constant in flight would need a new discretization and is a scenario's job, not a GCS's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from pymavlink.dialects.v20 import common as mavlink

from vehicles.autopilot import Autopilot
from vehicles.shared import SharedParamsError


@dataclass(frozen=True)
class ParamSpec:
    name: str
    group: str
    """Where the value lives: "autopilot" (settings), "limits", "gains", "payload", "model"."""
    attr: str
    lo: float = -math.inf
    hi: float = math.inf
    scale: float = 1.0
    """Parameter value = stored value * scale (degrees for radians)."""

    @property
    def writable(self) -> bool:
        return self.group != "model"


DEG = 180.0 / math.pi
SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("MIS_TAKEOFF_ALT", "autopilot", "takeoff_alt_m", 0.5, 500.0),
    ParamSpec("MPC_TKO_SPEED", "autopilot", "takeoff_speed", 0.1, 5.0),
    ParamSpec("MPC_LAND_SPEED", "autopilot", "land_speed", 0.1, 3.0),
    ParamSpec("COM_OF_LOSS_T", "autopilot", "offboard_loss_s", 0.1, 60.0),
    ParamSpec("GUID_TIMEOUT", "autopilot", "guided_timeout_s", 0.1, 60.0),
    ParamSpec("COM_DISARM_PRFLT", "autopilot", "disarm_preflight_s", 0.1, 600.0),
    ParamSpec("MPC_XY_P", "autopilot", "position_gain", 0.0, 5.0),
    ParamSpec("MPC_Z_P", "autopilot", "altitude_gain", 0.0, 5.0),
    ParamSpec("RTL_RETURN_ALT", "autopilot", "rtl_alt_m", 1.0, 500.0),
    ParamSpec("MPC_XY_VEL_MAX", "limits", "max_speed", 0.1, 30.0),
    ParamSpec("MPC_Z_VEL_MAX_UP", "limits", "max_climb", 0.1, 10.0),
    ParamSpec("MPC_Z_VEL_MAX_DN", "limits", "max_descent", 0.1, 10.0),
    ParamSpec("MPC_TILTMAX_AIR", "limits", "max_tilt", 5.0, 60.0, DEG),
    # The gains' ranges are where every loop keeps 2 dB and 10 deg of margin with the other gains
    # at their defaults (``python -m vehicles.tuning`` derives them; tests/test_tuning.py checks
    # them); a set is also refused when the new combination would not keep those margins.
    ParamSpec("SIM_TILT_P", "gains", "tilt_kp", 0.167, 1.51),
    ParamSpec("SIM_TILT_D", "gains", "tilt_kd", 0.0457, 0.195),
    ParamSpec("SIM_VXY_P", "gains", "velocity_kp", 0.00555, 1.13),
    ParamSpec("SIM_VXY_TI", "gains", "velocity_ti_s", 0.283, 129.0),
    ParamSpec("SIM_VZ_P", "gains", "climb_kp", 0.0178, 3.74),
    ParamSpec("SIM_VZ_TI", "gains", "climb_ti_s", 0.0875, 38.1),
    ParamSpec("SIM_PAYLOAD_KG", "payload", "payload_kg", 0.0, 20.0),
    ParamSpec("SIM_MASS_KG", "model", "mass_kg"),
    ParamSpec("SIM_DT", "model", "dt"),
    ParamSpec("SIM_ATT_K", "model", "attitude.gain"),
    ParamSpec("SIM_ATT_TAU", "model", "attitude.delay_s"),
    ParamSpec("SIM_ATT_TPROP", "model", "attitude.propulsion_tc_s"),
    ParamSpec("SIM_ATT_TDRAG", "model", "attitude.drag_tc_s"),
    ParamSpec("SIM_LAT_K", "model", "lateral.gain"),
    ParamSpec("SIM_LAT_TAU", "model", "lateral.delay_s"),
    ParamSpec("SIM_LAT_T", "model", "lateral.drag_tc_s"),
    ParamSpec("SIM_VERT_T", "model", "vertical.drag_tc_s"),
    ParamSpec("SIM_VERT_TMAX", "model", "vertical.max_thrust"),
)
BY_NAME = {s.name: s for s in SPECS}


class ParameterTable:
    """Reads and writes the live values behind ``SPECS`` for one vehicle."""

    def __init__(self, autopilot: Autopilot) -> None:
        self.ap = autopilot

    def __len__(self) -> int:
        return len(SPECS)

    def spec(self, name: str | None = None, index: int | None = None) -> ParamSpec | None:
        if name:
            return BY_NAME.get(name)
        if index is not None and 0 <= index < len(SPECS):
            return SPECS[index]
        return None

    def at(self, index: int) -> ParamSpec:
        """The parameter at ``index`` of the list (0 to ``len(self) - 1``)."""
        return SPECS[index]

    def index(self, spec: ParamSpec) -> int:
        return SPECS.index(spec)

    def get(self, spec: ParamSpec) -> float:
        model = self.ap.model
        if spec.group == "autopilot":
            value = getattr(self.ap.settings, spec.attr)
        elif spec.group == "payload":
            value = model.payload_kg
        elif spec.group == "model":
            value = model.params
            for part in spec.attr.split("."):
                value = getattr(value, part)
        else:
            value = getattr(getattr(model.params, spec.group), spec.attr)
        return float(value) * spec.scale

    def set(self, spec: ParamSpec, value: float) -> str | None:
        """Apply ``value``; returns why it was refused, or None."""
        if not spec.writable:
            return f"{spec.name} is read-only"
        if not math.isfinite(value) or not spec.lo <= value <= spec.hi:
            return f"{spec.name} must be in [{spec.lo:g}, {spec.hi:g}]"
        stored = value / spec.scale
        model = self.ap.model
        if spec.group == "autopilot":
            self.ap.apply_settings(**{spec.attr: stored})
        elif spec.group == "payload":
            model.set_payload(stored)
        else:
            group = replace(getattr(model.params, spec.group), **{spec.attr: stored})
            if spec.group == "gains":
                from vehicles.tuning import stability_problem

                problem = stability_problem(model.params.with_gains(group))
                if problem:
                    return f"{spec.name} {value:g} refused: {problem}"
            try:
                model.params = replace(model.params, **{spec.group: group})
            except SharedParamsError as exc:
                return f"{spec.name}: {exc}"
        return None

    def value_message(self, mav: mavlink.MAVLink, spec: ParamSpec) -> mavlink.MAVLink_message:
        return mav.param_value_encode(
            spec.name.encode(), self.get(spec), mavlink.MAV_PARAM_TYPE_REAL32, len(SPECS), self.index(spec)
        )
