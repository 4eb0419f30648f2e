"""Scenario files fuzzed (issue 16): random TOML built from a real scenario's grammar, with values
of every type put where they do not belong, keys removed and unknown keys added, and raw bytes.
Each file is a valid ``Scenario`` or one ``ScenarioError`` naming the file and its fields; no
other exception ever escapes the loader. Bounded and derandomized, so CI sees the same cases.
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path
from typing import Any

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from agents.scenario import Scenario, ScenarioError, parse_scenario

SOURCE = "fuzzed.toml"
BASE = tomllib.loads((Path(__file__).parent / "scenarios" / "quick3.toml").read_text())
SETTINGS = settings(max_examples=300, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])


def toml_value(v: Any) -> str:
    """One TOML value (inline tables for nested tables inside arrays)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string is a TOML basic string
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    return "{" + ", ".join(f"{json.dumps(k)} = {toml_value(x)}" for k, x in v.items()) + "}"


def toml_document(doc: dict[str, Any]) -> str:
    """A document: plain keys, then ``[table]``s, then ``[[array of tables]]``."""
    lines = [f"{json.dumps(k)} = {toml_value(v)}" for k, v in doc.items() if not _is_table(v) and not _is_aot(v)]
    for k, v in doc.items():
        if _is_table(v):
            lines.append(f"[{json.dumps(k)}]")
            lines += [f"{json.dumps(kk)} = {toml_value(vv)}" for kk, vv in v.items()]
        elif _is_aot(v):
            for entry in v:
                lines.append(f"[[{json.dumps(k)}]]")
                lines += [f"{json.dumps(kk)} = {toml_value(vv)}" for kk, vv in entry.items()]
    return "\n".join(lines) + "\n"


def _is_table(v: Any) -> bool:
    return isinstance(v, dict)


def _is_aot(v: Any) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


SCALARS = st.one_of(
    st.booleans(),
    st.integers(-(2**63), 2**63 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, -1, 1, 0.0, -0.0, 1e308, -1e-300, 2**31, 1e9]),
    st.text(max_size=12),
    st.sampled_from(["px4", "ardupilot", "arrival", "drop_payload", "new_target", "bundled:navigation", ""]),
)
VALUES = st.recursive(
    SCALARS,
    lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=6), inner, max_size=3)),
    max_leaves=8,
)
KEYS = st.sampled_from(
    [
        "name", "seed", "duration_s", "size_m", "altitude_m", "policy", "max_speed", "observation_range_m",
        "neighbours", "decision_hz", "start", "target", "payload_kg", "persona", "on", "action", "vehicles",
        "targets", "at_s", "mavlink", "system_id", "fence_margin_m", "max_altitude_m", "wind_ned", "unknown",
    ]
)  # fmt: skip


@st.composite
def mutated(draw: st.DrawFn) -> dict[str, Any]:
    """quick3's document with 1-6 edits: a value replaced, a key removed or an unknown key added,
    anywhere in the tree (top level, a table, an entry of an array of tables)."""
    doc = json.loads(json.dumps(BASE))  # a deep copy of plain data
    for _ in range(draw(st.integers(1, 6))):
        parent = _pick_table(draw, doc)
        edit = draw(st.sampled_from(["replace", "remove", "add"]))
        if edit == "remove" and parent:
            parent.pop(draw(st.sampled_from(sorted(parent))))
        elif edit == "replace" and parent:
            parent[draw(st.sampled_from(sorted(parent)))] = draw(VALUES)
        else:
            parent[draw(KEYS)] = draw(VALUES)
    return doc


def _pick_table(draw: st.DrawFn, doc: dict[str, Any]) -> dict[str, Any]:
    tables: list[dict[str, Any]] = [doc]
    for v in doc.values():
        if _is_table(v):
            tables.append(v)
        elif _is_aot(v):
            tables.extend(v)
    return draw(st.sampled_from(tables))


def check_one(text: str) -> None:
    """The property: a Scenario, or a ScenarioError naming the file, with a field for each problem."""
    try:
        scenario = parse_scenario(text, SOURCE)
    except ScenarioError as exc:
        assert exc.source == SOURCE and exc.problems
        assert all(p.field and p.reason for p in exc.problems), exc.problems
        assert str(exc).startswith(f"{len(exc.problems)} problem(s) in {SOURCE}:")
        return
    assert isinstance(scenario, Scenario) and scenario.vehicles


def test_the_base_scenario_is_valid() -> None:
    """The fuzz starts from a valid file, written back by this module's own TOML writer."""
    assert isinstance(parse_scenario(toml_document(BASE), SOURCE), Scenario)


@SETTINGS
@given(doc=mutated())
def test_a_mutated_scenario_is_valid_or_refused_naming_file_and_fields(doc: dict[str, Any]) -> None:
    check_one(toml_document(doc))


@SETTINGS
@given(data=st.binary(max_size=400) | st.text(max_size=400))
def test_garbage_is_refused_as_a_syntax_or_field_problem(data: bytes | str) -> None:
    text = data.decode("utf-8", errors="replace") if isinstance(data, bytes) else data
    check_one(text)
