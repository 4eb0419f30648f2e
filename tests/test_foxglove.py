"""Foxglove: the well-known-schema topics decode against Foxglove's official definitions (the
protobuf descriptors of ``foxglove-schemas-protobuf``, read with the JSON flavour's conventions),
and the layout in docs/ names topics and fields our recordings have."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from google.protobuf.descriptor import Descriptor, FieldDescriptor

from harness.recording import foxglove
from harness.recording.reader import Recording

ROOT = Path(__file__).resolve().parent.parent
GOLDEN = ROOT / "recordings" / "crossing3.mcap"
LAYOUT = ROOT / "docs" / "foxglove-layout.json"
OFFICIAL = {"foxglove.FrameTransforms": FrameTransforms.DESCRIPTOR, "foxglove.SceneUpdate": SceneUpdate.DESCRIPTOR}
TIME_TYPES = ("google.protobuf.Timestamp", "google.protobuf.Duration")
NUMBERS = (FieldDescriptor.TYPE_DOUBLE, FieldDescriptor.TYPE_FLOAT)
INTEGERS = (
    FieldDescriptor.TYPE_INT32,
    FieldDescriptor.TYPE_INT64,
    FieldDescriptor.TYPE_UINT32,
    FieldDescriptor.TYPE_UINT64,
    FieldDescriptor.TYPE_FIXED32,
    FieldDescriptor.TYPE_FIXED64,
)


def problems(value: object, descriptor: Descriptor, where: str = "") -> list[str]:
    """Where a JSON message breaks the official definition: unknown fields, wrong types, and
    times that are not Foxglove's {sec, nsec}."""
    if not isinstance(value, dict):
        return [f"{where or 'message'}: not an object"]
    out = []
    for name, item in value.items():
        field = descriptor.fields_by_name.get(name)
        path = f"{where}.{name}" if where else name
        if field is None:
            out.append(f"{path}: not a field of {descriptor.full_name}")
        elif field.is_repeated:
            if not isinstance(item, list):
                out.append(f"{path}: not a list")
            else:
                for i, element in enumerate(item):
                    out += _field_problems(element, field, f"{path}[{i}]")
        else:
            out += _field_problems(item, field, path)
    return out


def _field_problems(value: object, field: FieldDescriptor, path: str) -> list[str]:
    if field.type == FieldDescriptor.TYPE_MESSAGE:
        if field.message_type.full_name in TIME_TYPES:
            ok = (
                isinstance(value, dict)
                and set(value) == {"sec", "nsec"}
                and all(isinstance(v, int) and not isinstance(v, bool) for v in value.values())
                and 0 <= value["nsec"] < 10**9
            )
            return [] if ok else [f"{path}: not a {{sec, nsec}} time: {value!r}"]
        return problems(value, field.message_type, path)
    if field.type in NUMBERS:
        ok = isinstance(value, int | float) and not isinstance(value, bool)
    elif field.type in INTEGERS or field.type == FieldDescriptor.TYPE_ENUM:
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif field.type == FieldDescriptor.TYPE_STRING:
        ok = isinstance(value, str)
    elif field.type == FieldDescriptor.TYPE_BOOL:
        ok = isinstance(value, bool)
    else:
        ok = False
    return [] if ok else [f"{path}: {value!r} is not a {field.type} field"]


def foxglove_messages() -> dict[str, list[dict]]:
    with Recording(GOLDEN) as rec:
        names = {t.name: t.schema_name for t in rec.topics.values()}
        out: dict[str, list[dict]] = {}
        for m in rec.messages([t for t, schema in names.items() if schema in OFFICIAL]):
            out.setdefault(names[m.topic], []).append(m.json())
    return out


def test_the_recording_has_every_foxglove_topic() -> None:
    assert set(foxglove_messages()) == set(OFFICIAL)


@pytest.mark.parametrize("schema", sorted(OFFICIAL))
def test_every_message_decodes_against_the_official_schema(schema: str) -> None:
    messages = foxglove_messages()[schema]
    assert messages
    for message in messages:
        assert problems(message, OFFICIAL[schema]) == []


@pytest.mark.parametrize("schema", sorted(OFFICIAL))
def test_the_embedded_json_schemas_name_only_official_fields(schema: str) -> None:
    (ours,) = [s for name, s in foxglove.SCHEMAS.values() if name == schema]

    def walk(node: dict, descriptor: Descriptor, where: str) -> None:
        for name, sub in node.get("properties", {}).items():
            field = descriptor.fields_by_name.get(name)
            assert field is not None, f"{where}.{name} is not in {descriptor.full_name}"
            target = sub.get("items", sub) if sub.get("type") == "array" else sub
            if field.type == FieldDescriptor.TYPE_MESSAGE and field.message_type.full_name not in TIME_TYPES:
                walk(target, field.message_type, f"{where}.{name}")

    walk(ours, OFFICIAL[schema], schema)


def test_the_checker_finds_what_the_official_schema_forbids() -> None:
    good = {
        "transforms": [
            {
                "timestamp": {"sec": 1, "nsec": 5},
                "parent_frame_id": "world",
                "child_frame_id": "uav_0",
                "translation": {"x": 1.0, "y": 2, "z": 0.0},
                "rotation": {"x": 0, "y": 0, "z": 0, "w": 1},
            }
        ]
    }
    assert problems(good, FrameTransforms.DESCRIPTOR) == []
    bad = json.loads(json.dumps(good))
    bad["transforms"][0]["timestamp"] = 1.5
    bad["transforms"][0]["translation"]["q"] = 0.0
    bad["transforms"][0]["child_frame_id"] = 3
    assert len(problems(bad, FrameTransforms.DESCRIPTOR)) == 3


def test_the_layout_shows_topics_and_fields_the_recordings_have() -> None:
    layout = json.loads(LAYOUT.read_text())
    panels = layout["configById"]
    placed = set(re.findall(r"[A-Za-z0-9]+![A-Za-z0-9]+", json.dumps(layout["layout"])))
    assert placed == set(panels)
    with Recording(GOLDEN) as rec:
        topics = set(rec.topics)
        last = {m.topic: m.json() for m in rec.messages(["/swarm/velocity"])}
    three_d = panels["3D!swarm"]
    assert set(three_d["topics"]) <= topics and three_d["followTf"] == foxglove.WORLD
    series = [p["value"] for name, panel in panels.items() if name.startswith("Plot!") for p in panel["paths"]]
    assert len(series) == 18
    for value in series:
        topic, _, path = value.partition(".")
        assert topic in topics
        node = last[topic]
        for part in re.findall(r"[A-Za-z_]+|\[\d+\]", path):
            node = node[int(part[1:-1])] if part.startswith("[") else node[part]
        assert isinstance(node, float), value


def test_velocities_carry_actual_and_commanded_velocity() -> None:
    truths = {0: {"velocity": [3.0, 4.0, 0.5]}, 1: {"velocity": [0.0, -1.0, 0.0]}}
    v = foxglove.velocities(1_500_000_000, truths, {0: [2.0, 0.0]})
    assert v["timestamp"] == {"sec": 1, "nsec": 500_000_000}
    assert v["vehicles"][0] == {
        "id": 0,
        "actual": {"north": 3.0, "east": 4.0, "speed": 5.0},
        "commanded": {"north": 2.0, "east": 0.0, "speed": 2.0},
    }
    assert "commanded" not in v["vehicles"][1]


def test_the_batched_quaternions_have_the_bits_of_the_scalar_formula() -> None:
    """The transforms of every vehicle are computed as one batch: each must be, bit for bit, the
    plain-Python formula on its own (``contracts.portable``'s scalar sin and cos)."""
    import math
    import random

    import numpy as np

    from contracts import portable
    from harness.recording.foxglove import _quaternions_enu

    rng = random.Random(5)
    attitudes = [[rng.uniform(-3.2, 3.2) for _ in range(3)] for _ in range(200)] + [
        [0.0, 0.0, 0.0],
        [-0.0, 1e-300, 7.0],
    ]
    for (roll, pitch, yaw), q in zip(attitudes, _quaternions_enu(np.array(attitudes))):
        r, p, y = roll / 2, -pitch / 2, (math.pi / 2 - yaw) / 2
        cr, sr, cp, sp, cy, sy = (f(a) for a in (r, p, y) for f in (portable.cos, portable.sin))
        expected = {
            "w": cr * cp * cy + sr * sp * sy,
            "x": sr * cp * cy - cr * sp * sy,
            "y": cr * sp * cy + sr * cp * sy,
            "z": cr * cp * sy - sr * sp * cy,
        }
        assert {k: v.hex() for k, v in q.items()} == {k: v.hex() for k, v in expected.items()}
        assert all(type(v) is float for v in q.values())
