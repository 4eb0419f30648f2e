"""Foxglove's well-known schemas (JSON flavour), derived from a run's messages by the recorder.

``foxglove.FrameTransforms`` places each ``uav_<i>`` frame in ``world`` every tick. ``world`` is
ENU (x east, y north, z up; Foxglove's frames are right-handed and z-up) and the vehicle frames
are FLU, the conversion mavros uses: roll kept, pitch negated, yaw = pi/2 - heading.
``foxglove.SceneUpdate`` draws the vehicles (cubes in their own
frames) and the targets (discs of the goal radius in ``world``). Both carry simulated time in
their ``timestamp`` fields, which is what the 3D panel places them by. ``/swarm/velocity`` (not a
Foxglove schema) holds every vehicle's actual and commanded velocity under one name whatever the
run, so that one layout's plots (docs/foxglove-layout.json) serve every recording.
"""

from __future__ import annotations

import math

import numpy as np

from contracts import portable
from contracts.units import NS

TRANSFORMS_TOPIC = "/foxglove/transforms"
SCENE_TOPIC = "/foxglove/scene"
VELOCITY_TOPIC = "/swarm/velocity"
WORLD = "world"

_TIME = {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}}
_VEC3 = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
_QUAT = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}}
_COLOR = {"type": "object", "properties": {k: {"type": "number"} for k in "rgba"}}
_POSE = {"type": "object", "properties": {"position": _VEC3, "orientation": _QUAT}}
_PRIMITIVE = {"type": "object", "properties": {"pose": _POSE, "size": _VEC3, "color": _COLOR}}
_CYLINDER = {
    "type": "object",
    "properties": {
        "pose": _POSE,
        "size": _VEC3,
        "bottom_scale": {"type": "number"},
        "top_scale": {"type": "number"},
        "color": _COLOR,
    },
}

FRAME_TRANSFORMS_SCHEMA = {
    "title": "foxglove.FrameTransforms",
    "type": "object",
    "properties": {
        "transforms": {
            "type": "array",
            "items": {
                "type": "object",
                "properties": {
                    "timestamp": _TIME,
                    "parent_frame_id": {"type": "string"},
                    "child_frame_id": {"type": "string"},
                    "translation": _VEC3,
                    "rotation": _QUAT,
                },
            },
        }
    },
}
SCENE_UPDATE_SCHEMA = {
    "title": "foxglove.SceneUpdate",
    "type": "object",
    "properties": {
        "deletions": {"type": "array", "items": {"type": "object"}},
        "entities": {
            "type": "array",
            "items": {
                "type": "object",
                "properties": {
                    "timestamp": _TIME,
                    "frame_id": {"type": "string"},
                    "id": {"type": "string"},
                    "lifetime": _TIME,
                    "frame_locked": {"type": "boolean"},
                    "cubes": {"type": "array", "items": _PRIMITIVE},
                    "cylinders": {"type": "array", "items": _CYLINDER},
                },
            },
        },
    },
}
_AXES = {
    "type": "object",
    "properties": {k: {"type": "number"} for k in ("north", "east", "speed")},
    "description": "m/s",
}
VELOCITY_SCHEMA = {
    "title": "swarm.Velocities",
    "type": "object",
    "description": "Every vehicle's actual (ground truth) and commanded horizontal velocity at one tick, under a "
    "topic name that does not depend on the run, for plots (the Foxglove layout's).",
    "properties": {
        "timestamp": _TIME,
        "vehicles": {
            "type": "array",
            "items": {"type": "object", "properties": {"id": {"type": "integer"}, "actual": _AXES, "commanded": _AXES}},
        },
    },
}
SCHEMAS = {
    TRANSFORMS_TOPIC: ("foxglove.FrameTransforms", FRAME_TRANSFORMS_SCHEMA),
    SCENE_TOPIC: ("foxglove.SceneUpdate", SCENE_UPDATE_SCHEMA),
    VELOCITY_TOPIC: ("swarm.Velocities", VELOCITY_SCHEMA),
}


def stamp(t_ns: int) -> dict:
    return {"sec": t_ns // NS, "nsec": t_ns % NS}


def frame(index: int) -> str:
    return f"uav_{index}"


def transforms(t_ns: int, truths: dict[int, dict]) -> dict:
    """world -> uav_i for every vehicle (truth messages by vehicle index)."""
    ids = sorted(truths)
    rotations = _quaternions_enu(np.array([truths[i]["attitude"] for i in ids], dtype=float).reshape(-1, 3))
    out = []
    for i, rotation in zip(ids, rotations):
        n, e, d = truths[i]["position"]
        out.append(
            {
                "timestamp": stamp(t_ns),
                "parent_frame_id": WORLD,
                "child_frame_id": frame(i),
                "translation": {"x": e, "y": n, "z": -d},
                "rotation": rotation,
            }
        )
    return {"transforms": out}


def scene(t_ns: int, vehicles: list[int], targets: dict[int, list[float]], goal_radius_m: float) -> dict:
    """Vehicles as cubes in their frames, targets as goal-radius discs in world."""
    entities = [
        {
            "timestamp": stamp(t_ns),
            "frame_id": frame(i),
            "id": f"vehicle/{i}",
            "lifetime": stamp(0),
            "frame_locked": True,
            "cylinders": [],
            "cubes": [
                {
                    "pose": _pose(0.0, 0.0, 0.0),
                    "size": {"x": 0.5, "y": 0.5, "z": 0.15},
                    "color": {"r": 0.1, "g": 0.4, "b": 0.9, "a": 1.0},
                }
            ],
        }
        for i in vehicles
    ]
    entities += [
        {
            "timestamp": stamp(t_ns),
            "frame_id": WORLD,
            "id": f"target/{i}",
            "lifetime": stamp(0),
            "frame_locked": False,
            "cubes": [],
            "cylinders": [
                {
                    "pose": _pose(e, n, 0.05),
                    "size": {"x": 2 * goal_radius_m, "y": 2 * goal_radius_m, "z": 0.1},
                    "bottom_scale": 1.0,
                    "top_scale": 1.0,
                    "color": {"r": 0.1, "g": 0.8, "b": 0.2, "a": 0.4},
                }
            ],
        }
        for i, (n, e) in sorted(targets.items())
    ]
    return {"deletions": [], "entities": entities}


def velocities(t_ns: int, truths: dict[int, dict], commands: dict[int, list[float]]) -> dict:
    """Actual and (where the agent's state is there) commanded velocity of every vehicle."""

    def axes(north: float, east: float) -> dict:
        return {"north": north, "east": east, "speed": portable.hypot(north, east)}

    out = []
    for i in sorted(truths):
        entry = {"id": i, "actual": axes(*truths[i]["velocity"][:2])}
        if i in commands:
            entry["commanded"] = axes(*commands[i])
        out.append(entry)
    return {"timestamp": stamp(t_ns), "vehicles": out}


def _pose(x: float, y: float, z: float) -> dict:
    return {"position": {"x": x, "y": y, "z": z}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}


def _quaternions_enu(attitude: np.ndarray) -> list[dict]:
    """Body attitudes from NED (N, 3) roll/pitch/yaw (FRD body) to ENU (FLU body), as quaternions:
    the same operations on each as on a scalar, so the same bits (``contracts.portable``'s ufuncs
    are its scalar functions, bit for bit)."""
    half = np.stack([attitude[:, 0] / 2, -attitude[:, 1] / 2, (math.pi / 2 - attitude[:, 2]) / 2])
    (cr, cp, cy), (sr, sp, sy) = portable.ufunc("cos")(half), portable.ufunc("sin")(half)
    w = cr * cp * cy + sr * sp * sy
    x = sr * cp * cy - cr * sp * sy
    y = cr * sp * cy + sr * cp * sy
    z = cr * cp * sy - sr * sp * cy
    return [{"w": a, "x": b, "y": c, "z": d} for a, b, c, d in zip(w.tolist(), x.tolist(), y.tolist(), z.tolist())]
