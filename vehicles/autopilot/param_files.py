"""Parameter files as ground stations write them, read and written.

- ArduPilot's (MAVProxy ``param save``, Mission Planner ``.param``): one ``NAME VALUE`` or
  ``NAME,VALUE`` a line.
- QGroundControl's ``.params`` (PX4's usual file, and QGC's for ArduPilot too): tab-separated
  ``SYSID COMPID NAME VALUE TYPE`` lines under a ``#`` header.

Both are read for either persona (a line's field count tells them apart); ``#`` starts a comment.
Every refusal names the file, the line and why.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path

from contracts.errors import ConfigError
from vehicles.autopilot.param_tables import REAL32, TABLES, ParamSpec

MAX_BYTES = 1_000_000
"""The largest parameter file read (ArduPilot's full list is about 40 kB)."""


def parse(text: str, persona: str, source: str = "<params>") -> tuple[tuple[str, float], ...]:
    """(name, value) of each line, in order; ``ConfigError`` naming ``source:line`` for a line
    that is not a parameter of ``persona`` with a finite value."""
    names = {s.name for s in TABLES[persona]}
    out: list[tuple[str, float]] = []
    for number, raw in enumerate(text.splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        fields = line.replace(",", " ").split() if "\t" not in line else line.split("\t")
        fields = [f.strip() for f in fields if f.strip()]
        if len(fields) == 2:
            name, value = fields
        elif len(fields) == 5:
            name, value = fields[2], fields[3]
        else:
            raise ConfigError(f"{source}:{number}: expected NAME VALUE or SYSID COMPID NAME VALUE TYPE, got {raw!r}")
        if name not in names:
            raise ConfigError(f"{source}:{number}: {name} is not a {persona} parameter of this vehicle")
        try:
            number_value = float(value)
        except ValueError:
            raise ConfigError(f"{source}:{number}: {name}: {value!r} is not a number") from None
        if not math.isfinite(number_value):
            raise ConfigError(f"{source}:{number}: {name}: {value!r} is not finite")
        out.append((name, number_value))
    return tuple(out)


def load(path: Path, persona: str) -> tuple[tuple[str, float], ...]:
    """``parse`` of a file; ``ConfigError`` when it cannot be read."""
    try:
        if path.stat().st_size > MAX_BYTES:
            raise ConfigError(f"{path}: larger than {MAX_BYTES} bytes")
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: {exc}") from None
    return parse(text, persona, str(path))


def dump(values: Iterable[tuple[ParamSpec, float]], persona: str, system_id: int = 1) -> str:
    """The file the persona's usual ground station writes: MAVProxy's for ArduPilot, QGC's for PX4."""
    if persona == "ardupilot":
        return "".join(f"{spec.name:<16} {_text(spec, v)}\n" for spec, v in values)
    head = f"# Onboard parameters for Vehicle {system_id}\n#\n# Vehicle-Id Component-Id Name Value Type\n"
    rows = (f"{system_id}\t1\t{spec.name}\t{_text(spec, v)}\t{spec.kind}\n" for spec, v in values)
    return head + "".join(rows)


def _text(spec: ParamSpec, value: float) -> str:
    return repr(float(value)) if spec.kind == REAL32 else str(int(value))


__all__ = ["dump", "load", "parse"]
