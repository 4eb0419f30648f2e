"""Reading a parsed TOML table field by field, collecting every problem instead of stopping at
the first: each names the field's dotted path, the line it is on and the reason."""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

from agents.scenario.model import Environment, Point, Problem


class FieldReader:
    """Typed readers for one file's fields; ``problems`` collects what they refuse."""

    def __init__(self, text: str, base_dir: Path | None) -> None:
        self.lines = key_lines(text)
        self.base_dir = base_dir
        self.problems: list[Problem] = []

    def fail(self, path: str, reason: str) -> None:
        self.problems.append(Problem(path, reason, self.lines.get(path) or self.lines.get(path.rsplit(".", 1)[0])))

    def known(self, table: dict, path: str, allowed: set[str]) -> None:
        for key in table:
            if key not in allowed:
                self.fail(join(path, key), f"unknown field (known: {', '.join(sorted(allowed))})")

    def number(
        self,
        table: dict,
        path: str,
        key: str,
        default: float | None = None,
        lo: float = -math.inf,
        hi: float = math.inf,
        positive: bool = False,
    ) -> float:
        where = join(path, key)
        value = table.get(key, default)
        if value is None:
            self.fail(where, "required")
            return math.nan
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            self.fail(where, f"must be a number, got {value!r}")
            return math.nan
        if positive and value <= 0:
            self.fail(where, f"must be > 0, got {value}")
        elif not lo <= value <= hi:
            self.fail(where, f"must be in [{lo:g}, {hi:g}], got {value}")
        return float(value)

    def integer(self, table: dict, path: str, key: str, default: int | None, lo: int, hi: int) -> int:
        where = join(path, key)
        value = table.get(key, default)
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(where, f"must be an integer, got {value!r}" if value is not None else "required")
            return lo
        if not lo <= value <= hi:
            self.fail(where, f"must be in [{lo}, {hi}], got {value}")
        return value

    def choice(self, table: dict, path: str, key: str, default: str | None, options: tuple[str, ...]) -> str:
        where = join(path, key)
        value = table.get(key, default)
        if value not in options:
            self.fail(where, f"must be one of {', '.join(options)}, got {value!r}" if value is not None else "required")
            return options[0]
        return value

    def text(self, table: dict, path: str, key: str, default: str | None = None) -> str:
        value = table.get(key, default)
        if not isinstance(value, str):
            self.fail(join(path, key), "required" if value is None else f"must be a string, got {value!r}")
            return ""
        return value

    def point(self, value: Any, where: str, env: Environment | None) -> Point:
        ok = (
            isinstance(value, list)
            and len(value) == 2
            and all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in value)
        )
        if not ok:
            self.fail(where, f"must be [north, east] in metres, got {value!r}")
            return (0.0, 0.0)
        p = (float(value[0]), float(value[1]))
        if env is not None and not env.contains(p):
            self.fail(where, f"{list(p)} is outside the {env.size_m[0]:g} x {env.size_m[1]:g} m environment")
        return p

    def table(self, data: dict, key: str, required: bool = True) -> dict:
        value = data.get(key)
        if value is None:
            if required:
                self.fail(key, "required table is missing")
            return {}
        if not isinstance(value, dict):
            self.fail(key, "must be a table")
            return {}
        return value


def is_index(value: Any) -> bool:
    """An integer that is not a boolean (TOML's true is no vehicle index)."""
    return isinstance(value, int) and not isinstance(value, bool)


def join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def key_lines(text: str) -> dict[str, int]:
    """Line number of every ``key =`` in the file, by dotted path (``vehicles[2].payload_kg``)."""
    lines: dict[str, int] = {}
    table, counters = "", dict[str, int]()
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if m := re.fullmatch(r"\[\[\s*([\w.]+)\s*\]\]", line):
            name = m.group(1)
            counters[name] = counters.get(name, -1) + 1
            table = f"{name}[{counters[name]}]"
            lines.setdefault(table, number)
        elif m := re.fullmatch(r"\[\s*([\w.]+)\s*\]", line):
            table = m.group(1)
            lines.setdefault(table, number)
        elif m := re.match(r"([\w-]+)\s*=", line):
            lines.setdefault(join(table, m.group(1)), number)
    return lines
