"""The messages of a run's bus and their JSON schemas (the recorder writes one per channel).

Every JSON message carries ``t_ns``, its simulated time in nanoseconds, the same value as the
bus stamp and the recording's log time. Positions and velocities are metres and metres per
second in the scenario's frame: north, east (and down) of the environment's centre.

Raw MAVLink streams (``vehicle/<i>/mavlink/in`` and ``/out``) carry the datagrams of a
vehicle's link as they crossed it: whole MAVLink 2 frames back to back, message encoding
``mavlink2`` (not a well-known MCAP encoding; described by the schema name).
"""

from __future__ import annotations

import fnmatch
import json
import math
from typing import Any

import orjson

from contracts import __version__

PROFILE = "swarm"
"""The MCAP profile of a run's recording."""
LIBRARY = f"swarm-harness {__version__}"
"""The MCAP header's library field."""
MAVLINK_ENCODING = "mavlink2"
MAVLINK_SCHEMA = "mavlink.v2.frames"
"""Schema name of raw link channels: MAVLink 2 frames concatenated, as one UDP datagram."""

_NUM = {"type": "number"}
_INT = {"type": "integer"}
_STR = {"type": "string"}
_BOOL = {"type": "boolean"}


def _vec(n: int, what: str) -> dict:
    return {"type": "array", "items": _NUM, "minItems": n, "maxItems": n, "description": what}


def _obj(title: str, props: dict[str, dict], description: str) -> dict:
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "description": description,
        "type": "object",
        "properties": {"t_ns": {**_INT, "description": "simulated time, ns"}, **props},
        "required": ["t_ns", *props],
    }


AGENT_STATE = _obj(
    "AgentState",
    {
        "id": _INT,
        "position": _vec(2, "north, east (m)"),
        "velocity": _vec(2, "north, east (m/s)"),
        "altitude_m": _NUM,
        "remaining_m": _NUM,
        "phase": _STR,
        "command": _vec(2, "commanded velocity (m/s)"),
        "tick_ns": {
            **_INT,
            "description": "t_ns of the tick message the decision used, -1 for none (process replay "
            "on the wall clock takes the same one)",
        },
    },
    "What agent i knows of itself (from its vehicle's MAVLink) and last commanded.",
)

AGENT_STATE["properties"]["heard"] = {
    "type": "array",
    "items": {**_vec(2, "id, t_ns"), "items": _INT},
    "description": "wall clock only: the peers' states this decision heard, as (id, t_ns), for process replay",
}
AGENT_STATE["properties"]["holding"] = {
    **_BOOL,
    "description": "wall clock only, while true: flying, hovering until the whole swarm is flying",
}
EVENT = _obj(
    "Event",
    {"kind": _STR, "name": _STR, "detail": {"type": "object"}},
    "Process starts and exits, timeline events, the run's outcome; an agent's phases and safety limits.",
)

DROP_PAYLOAD = "drop_payload"
"""A tick's one-shot event: release the payload (the timeline's drop_payload)."""
SWARM_STARTED = "swarm_started"
"""A tick's one-shot event in lockstep: every agent was flying at the tick before, so each agent
hovering after its take-off flies on (the start gate; on the wall clock the agents hear it)."""

SCHEMAS: dict[str, tuple[str, dict]] = {
    "clock": ("swarm.Clock", _obj("Clock", {"tick": _INT}, "The lockstep clock: tick k starts at t_ns = k * period.")),
    "event": ("swarm.Event", EVENT),
    "agent/*/event": ("swarm.Event", EVENT),
    "vehicle/*/truth": (
        "swarm.VehicleTruth",
        _obj(
            "VehicleTruth",
            {
                "position": _vec(3, "north, east, down (m)"),
                "velocity": _vec(3, "north, east, down (m/s)"),
                "attitude": _vec(3, "roll, pitch, yaw (rad)"),
                "armed": _BOOL,
                "mode": _STR,
                "on_ground": _BOOL,
                "payload_kg": _NUM,
                "refused_datagrams": {
                    **_INT,
                    "description": "datagrams from other addresses than the agent's so far (lockstep), dropped unread",
                },
                "refused_frames": {
                    **_INT,
                    "description": "frames of another system than the agent's so far (lockstep)",
                },
            },
            "Ground truth of one emulated vehicle (for scoring and the recording, never agents).",
        ),
    ),
    "vehicle/*/physics": (
        "swarm.ServoPhysics",
        _obj(
            "ServoPhysics",
            {
                "time_s": {**_NUM, "description": "physics time since the firmware's first frame (s)"},
                "frame": {**_INT, "description": "the firmware's frame count"},
                "pwm": {"type": "array", "items": _INT, "description": "the motors' servo outputs (us)"},
                "mix": _vec(4, "throttle (0-1), roll, pitch, yaw efforts: ArduPilot's mixer inverted"),
                "position": _vec(3, "north, east, down from the vehicle's home (m)"),
                "velocity": _vec(3, "north, east, down (m/s)"),
                "attitude": _vec(3, "roll, pitch, yaw (rad)"),
                "gyro": _vec(3, "body rates x, y, z (rad/s)"),
                "accel_body": _vec(3, "specific force in the body frame, gravity included (m/s^2)"),
                "counts": {"type": "object", "description": "frames, resent, lost, restarts, refusals so far"},
            },
            "The identified model as real firmware's physics (vehicles --backend ardupilot-json): "
            "what it answered and the servo outputs it was given, every 0.1 s of physics time.",
        ),
    ),
    "targets": (
        "swarm.Targets",
        _obj(
            "Targets",
            {"targets": {"type": "array", "items": _vec(2, "north, east (m)")}},
            "Every vehicle's target, at the start and whenever the timeline changes one.",
        ),
    ),
    "agent/*/state": ("swarm.AgentState", AGENT_STATE),
    "agent/*/tick": (
        "swarm.AgentTick",
        _obj(
            "AgentTick",
            {
                "tick": _INT,
                "target": _vec(2, "north, east (m)"),
                "events": {"type": "array", "items": _STR},
                "neighbours": {"type": "array", "items": AGENT_STATE},
            },
            "Agent i's input for one tick: its target, one-shot events (drop_payload; swarm_started: "
            "every agent was flying at the previous tick), and the state messages of the agents it "
            "heard, as they published them at the previous tick.",
        ),
    ),
}
"""Key pattern (after ``swarm/<run>/``) -> (schema name, JSON schema)."""


def schema_for(relative_key: str) -> tuple[str, dict | None, str]:
    """(schema name, JSON schema or None, message encoding) of a key below the run prefix."""
    if fnmatch.fnmatchcase(relative_key, "vehicle/*/mavlink/*"):
        return MAVLINK_SCHEMA, None, MAVLINK_ENCODING
    for pattern, (name, schema) in SCHEMAS.items():
        if fnmatch.fnmatchcase(relative_key, pattern):
            return name, schema, "json"
    return "swarm.Unknown", {"type": "object"}, "json"


def known_key(relative_key: str, members: int | None = None) -> bool:
    """Whether a key below the run prefix is one of the run's layout (a schema's, or a raw link),
    and, given the run's ``members``, of one of its vehicles or agents."""
    patterns = ("vehicle/*/mavlink/in", "vehicle/*/mavlink/out", *SCHEMAS)
    if not any(fnmatch.fnmatchcase(relative_key, pattern) for pattern in patterns):
        return False
    role, _, rest = relative_key.partition("/")
    if members is None or role not in ("vehicle", "agent"):
        return True
    index = rest.partition("/")[0]
    return index.isdigit() and int(index) < members


_ORJSON = orjson.OPT_SORT_KEYS | orjson.OPT_SERIALIZE_NUMPY


def canonical_json(obj: Any) -> bytes:
    """JSON bytes that depend only on the value: sorted keys, no whitespace, no NaN or infinity
    (``ValueError``).

    orjson writes them, 10x faster than ``json.dumps`` (every message of a run passes here): a
    float as its shortest round-trip digits, an exponent without padding or ``+`` (``1e-5``,
    ``1e16``; ``json.dumps`` writes ``1e-05``, ``1e+16``). orjson writes NaN and the infinities as
    ``null``, so a document with a ``null`` is checked for them (no message of a run's hot path
    holds one). What orjson does not take (a dict with keys other than strings, an integer past 64
    bits) is written by ``json.dumps``, in its own float format."""
    try:
        out = orjson.dumps(obj, option=_ORJSON)
    except orjson.JSONEncodeError:
        return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False).encode()
    if b"null" in out:
        json.dumps(obj, allow_nan=False, default=_plain)  # raises ValueError for a NaN or an infinity
    return out


def _plain(obj: Any) -> Any:
    """What orjson wrote of an object ``json`` does not take, as far as NaN goes: a numpy value as
    Python's (``tolist``), anything else (a dataclass, an enum) as nothing to check."""
    return obj.tolist() if hasattr(obj, "tolist") else None


def parse_json(payload: bytes | str) -> Any:
    """The value of a JSON document, or ``ValueError`` (``json.JSONDecodeError``).

    orjson, 3-6x ``json.loads`` on a tick's messages (``bench/bench_intake.py``): for every
    document ``json.dumps`` writes it gives the same value, float for float
    (``tests/test_parse_json.py``). It is stricter on what no sender here writes: NaN and
    Infinity, a number past a double's range, a lone surrogate, a byte-order mark, nesting
    deeper than 1,024 (where ``json.loads`` raises ``RecursionError``, no ``ValueError``) are
    each refused. An integer past 64 bits comes back as a float.
    """
    return orjson.loads(payload)


def event(t_ns: int, kind: str, name: str, **detail: Any) -> dict:
    return {"t_ns": t_ns, "kind": kind, "name": name, "detail": detail}


def finite_number(x: object) -> bool:
    """``x`` is a finite int or float and not a bool: what a message's number must be (an int of
    any size is finite, and is never converted to a float, which overflows past 1e308)."""
    if isinstance(x, bool) or not isinstance(x, int | float):
        return False
    return isinstance(x, int) or math.isfinite(x)


def within(x: object, bound: float) -> bool:
    """``x`` is a finite number (``finite_number``) in [-bound, bound]; ``bound`` is finite.
    Every state and truth of every tick passes here, so the plain float and int that JSON gives
    are checked first, by comparison alone (False for NaN and the infinities, exact for ints)."""
    if type(x) is float or type(x) is int:
        return -bound <= x <= bound
    return finite_number(x) and -bound <= x <= bound  # type: ignore[operator]
