"""swarm plot (the series it draws) and swarm export --tlog (read back by pymavlink's tools)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil

from harness.cli.main import main
from harness.recording.inspection import decode_strict
from harness.recording.plots import FlightData, flight_data
from harness.recording.reader import Recording, recorded_run
from vehicles.autopilot.telemetry import EPOCH_US

GOLDEN = Path(__file__).resolve().parent.parent / "recordings" / "crossing3.mcap"
MAVLOGDUMP = Path(sys.executable).parent / "mavlogdump.py"


def frame_types(topic: str) -> list[tuple[int, str]]:
    with Recording(GOLDEN) as rec:
        return [(m.log_time_ns, f.get_type()) for m in rec.messages([topic]) for f in decode_strict(m.data)]


def test_the_flight_data_are_the_recorded_series() -> None:
    f = flight_data(GOLDEN)
    scenario = recorded_run(GOLDEN).scenario
    assert f.position_ne.shape == (101, 3, 2) and f.t_s[0] == 0.0 and f.t_s[-1] == 10.0
    np.testing.assert_allclose(f.position_ne[0], [v.start for v in scenario.vehicles], atol=1e-9)
    np.testing.assert_array_equal(f.targets[0][1], [v.target for v in scenario.vehicles])
    k = 90
    where = np.concatenate([f.position_ne, f.down[..., None]], axis=-1)
    pairs = [np.linalg.norm(where[k, i] - where[k, j]) for i in range(3) for j in range(i + 1, 3)]
    assert f.airborne[k].all() and f.min_separation[k] == min(pairs)  # 3-D, as the score judges collisions
    with Recording(GOLDEN) as rec:
        summary = {k: json.loads(v) for k, v in rec.metadata()["summary"].items()}
    assert len(f.collisions) == summary["collisions"]  # the series find what the run's score found
    assert np.nanmin(f.min_separation) == summary["min_separation_m"]
    assert np.isnan(f.min_separation[0])  # all on the ground
    with Recording(GOLDEN) as rec:
        state = [m.json() for m in rec.messages(["swarm/crossing3/agent/1/state"])][k]
    np.testing.assert_array_equal(f.command_ne[k, 1], state["command"])
    assert f.speed[k, 1] == np.hypot(*f.velocity_ne[k, 1])


def test_collisions_are_found_where_each_began() -> None:
    t = np.arange(5) * 0.1
    north = np.array([[0.0, 3.0], [0.0, 0.5], [0.0, 0.2], [0.0, 3.0], [0.0, 0.4]])  # closer than 1 m twice
    position = np.stack([north, np.zeros_like(north)], axis=-1)
    f = FlightData("t", t, position, np.full((5, 2), -5.0), np.zeros((5, 2, 2)), np.ones((5, 2), bool),
                   np.zeros((5, 2, 2)), [], 2.0)  # fmt: skip
    assert f.collisions == [(1, 0, 1), (4, 0, 1)]
    grounded = FlightData("t", t, position, np.full((5, 2), -5.0), np.zeros((5, 2, 2)),
                          np.array([[True, False]] * 5), np.zeros((5, 2, 2)), [], 2.0)  # fmt: skip
    assert grounded.collisions == [] and np.isnan(grounded.min_separation).all()


def test_swarm_plot_writes_a_png(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "flight.png"
    assert main(["plot", str(GOLDEN), "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 20_000
    assert "3 vehicles over 10.0 s" in capsys.readouterr().out


def test_each_vehicle_gets_a_tlog_that_pymavlink_reads_in_order(tmp_path: Path) -> None:
    assert main(["export", str(GOLDEN), "--tlog", str(tmp_path)]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["vehicle_0.tlog", "vehicle_1.tlog", "vehicle_2.tlog"]
    expected = sorted(
        [(t, 0, kind) for t, kind in frame_types("swarm/crossing3/vehicle/1/mavlink/out")]
        + [(t, 1, kind) for t, kind in frame_types("swarm/crossing3/vehicle/1/mavlink/in")],
        key=lambda e: e[:2],
    )  # by time, telemetry first; each direction in its order
    log = mavutil.mavlink_connection(str(tmp_path / "vehicle_1.tlog"))
    got = []
    while (msg := log.recv_match()) is not None:
        got.append((round(msg._timestamp * 1e6), msg.get_type(), msg.get_srcSystem()))
    assert [kind for _, kind, _ in got] == [kind for _, _, kind in expected]
    assert [t for t, _, _ in got] == [EPOCH_US + t // 1000 for t, _, _ in expected]
    assert {sysid for _, kind, sysid in got if kind == "SET_POSITION_TARGET_LOCAL_NED"} == {2}  # from the agent


def test_mavlogdump_reads_the_export(tmp_path: Path) -> None:
    assert main(["export", str(GOLDEN), "--tlog", str(tmp_path)]) == 0
    command = [sys.executable, str(MAVLOGDUMP), "--types", "LOCAL_POSITION_NED", str(tmp_path / "vehicle_0.tlog")]
    done = subprocess.run(command, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert len(lines) == sum(
        1 for _, kind in frame_types("swarm/crossing3/vehicle/0/mavlink/out") if kind == "LOCAL_POSITION_NED"
    )
    assert lines[0].startswith("2026-01-01 00:00:00") and "LOCAL_POSITION_NED" in lines[0]


def test_mavlink_json_export_decodes_every_frame_with_a_schema_per_type(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """What Foxglove needs to show MAVLink fields: JSON messages under a JSON schema, one topic per
    type; the values are pymavlink's decoding of the recorded frames, and the file checks clean."""
    out = tmp_path / "decoded.mcap"
    assert main(["export", str(GOLDEN), "--mavlink-json", str(out)]) == 0
    assert "messages on" in capsys.readouterr().out
    raw = frame_types("swarm/crossing3/vehicle/0/mavlink/out")
    with Recording(out) as rec:
        topic = "swarm/crossing3/vehicle/0/mavlink/out/LOCAL_POSITION_NED"
        decoded = [(m.log_time_ns, m.json()) for m in rec.messages([topic])]
        schema = rec.schema(topic)
    assert [t for t, _ in decoded] == [t for t, kind in raw if kind == "LOCAL_POSITION_NED"]
    with Recording(GOLDEN) as rec:
        first = next(
            f
            for m in rec.messages(["swarm/crossing3/vehicle/0/mavlink/out"])
            for f in decode_strict(m.data)
            if f.get_type() == "LOCAL_POSITION_NED"
        )
    assert decoded[0][1]["x"] == first.x and decoded[0][1]["_sysid"] == 1
    assert schema is not None
    props = schema["properties"]
    assert props["x"] == {"type": ["number", "null"], "description": "m"} and props["time_boot_ms"]["type"] == "integer"
    assert main(["doctor", str(out)]) == 0
