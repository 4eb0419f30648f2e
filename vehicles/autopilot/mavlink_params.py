"""The parameter protocol: what PARAM_REQUEST_LIST lists and PARAM_SET changes, in the persona's
names (``vehicles.autopilot.param_tables``) and its encoding of integers.

PX4 sends an INT32 parameter's bits in PARAM_VALUE's float field (it advertises
PARAM_ENCODE_BYTEWISE); ArduPilot sends the integer's value as a float (PARAM_FLOAT, a C cast).
"""

from __future__ import annotations

import math
import struct
from dataclasses import replace

from pymavlink.dialects.v20 import common as mavlink

from vehicles.autopilot.flight import Autopilot
from vehicles.autopilot.param_tables import INT32, TABLES, ParamSpec
from vehicles.dynamics.shared import SharedParamsError


class ParameterTable:
    """Reads and writes the live values behind one persona's table for one vehicle."""

    def __init__(self, autopilot: Autopilot, system_id: int) -> None:
        self.ap = autopilot
        self.system_id = system_id
        self.specs = TABLES[autopilot.persona.name]
        self._by_name = {s.name: s for s in self.specs}
        self._index = {s.name: i for i, s in enumerate(self.specs)}
        self.bytewise = bool(
            autopilot.persona.firmware.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
        )
        """INT32 values travel as their bits (what the persona advertises: PX4)."""

    def __len__(self) -> int:
        return len(self.specs)

    def spec(self, name: str | None = None, index: int | None = None) -> ParamSpec | None:
        if name:
            return self._by_name.get(name)
        if index is not None and 0 <= index < len(self.specs):
            return self.specs[index]
        return None

    def at(self, index: int) -> ParamSpec:
        """The parameter at ``index`` of the list (0 to ``len(self) - 1``)."""
        return self.specs[index]

    def index(self, spec: ParamSpec) -> int:
        return self._index[spec.name]

    def get(self, spec: ParamSpec) -> float:
        """The parameter's value in the firmware's units."""
        group, _, attr = spec.where.partition(".")
        model = self.ap.model
        if group == "settings":
            value: object = getattr(self.ap.settings, attr)
        elif group == "identity":
            value = self.system_id
        elif group == "payload":
            value = model.payload_kg
        elif group == "model":
            value = model.params
            for part in attr.split("."):
                value = getattr(value, part)
        else:
            value = getattr(getattr(model.params, group), attr)
        out = float(value) * spec.scale  # type: ignore[arg-type]
        return float(round(out)) if spec.integer else out

    def set(self, spec: ParamSpec, value: float) -> str | None:
        """Apply ``value`` (firmware units); returns why it was refused, or None."""
        if not spec.writable:
            return f"{spec.name} is read-only"
        if not math.isfinite(value) or not spec.lo <= value <= spec.hi:
            return f"{spec.name} must be in [{spec.lo:g}, {spec.hi:g}]"
        if spec.integer:
            value = float(round(value))
        for where in (spec.where, *spec.also):
            reason = self._store(spec.name, where, value / spec.scale)
            if reason:
                return reason
        return None

    def _store(self, name: str, where: str, stored: float) -> str | None:
        group, _, attr = where.partition(".")
        model = self.ap.model
        if group == "settings":
            kind = type(getattr(self.ap.settings, attr))
            self.ap.apply_settings(**{attr: kind(stored)})
            return None
        if group == "payload":
            model.set_payload(stored)
            return None
        try:
            part = replace(getattr(model.params, group), **{attr: stored})
        except ValueError as exc:
            return f"{name}: {exc}"
        if group == "gains":
            from vehicles.dynamics.tuning import stability_problem

            problem = stability_problem(model.params.with_gains(part))
            if problem:
                return f"{name} {stored:g} refused: {problem}"
        try:
            model.params = replace(model.params, **{group: part})
        except (SharedParamsError, ValueError) as exc:  # the model's own checks (a limit of 0)
            return f"{name}: {exc}"
        return None

    def align(self) -> None:
        """At boot: one number for every place a parameter drives (``ParamSpec.also``), as the
        firmware has. Where one of them is the model's limit, the model's value (the airframe's:
        ArduPilot's WPNAV_SPEED is then the model's 12 m/s, GUIDED's limit and the cruise speed);
        the model itself is not changed (vehicles sharing a model could not)."""
        for spec in self.specs:
            wheres = (spec.where, *spec.also)
            model = [w for w in wheres if w.startswith(("limits.", "gains."))]
            if not model:
                continue
            group, _, attr = model[0].partition(".")
            stored = float(getattr(getattr(self.ap.model.params, group), attr))
            for where in wheres:
                if where.startswith("settings."):
                    self._store(spec.name, where, stored)

    def decode(self, spec: ParamSpec, raw: float, sent_type: int) -> float:
        """A PARAM_SET's value: PX4's INT32 parameters arrive as their bits in the float when the
        sender says INT32 (QGroundControl, MAVSDK); a REAL32 value is taken as the number it is
        (MAVProxy's ``param set``)."""
        if self.bytewise and spec.kind == INT32 and sent_type == INT32:
            return float(struct.unpack("<i", struct.pack("<f", raw))[0])
        return raw

    def encode(self, spec: ParamSpec) -> float:
        """PARAM_VALUE's float field for the parameter's value now."""
        value = self.get(spec)
        if self.bytewise and spec.kind == INT32:
            return struct.unpack("<f", struct.pack("<i", int(value)))[0]
        return value

    def value_message(self, mav: mavlink.MAVLink, spec: ParamSpec) -> mavlink.MAVLink_message:
        return mav.param_value_encode(spec.name.encode(), self.encode(spec), spec.kind, len(self), self.index(spec))


__all__ = ["ParameterTable"]
