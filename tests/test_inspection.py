"""swarm info and swarm doctor: what a recording holds, and every kind of damage found."""

from __future__ import annotations

import json
import random
from pathlib import Path

import pytest

from contracts.messages import AGENT_STATE
from harness.cli.main import main
from harness.recording.inspection import decode_strict, doctor, json_problems
from harness.recording.writer import McapWriter
from tests.recordings import PREFIX, frames, position, write_swarm_file


@pytest.fixture
def good(tmp_path: Path) -> Path:
    path = tmp_path / "good.mcap"
    write_swarm_file(path)
    return path


def test_info_lists_duration_topics_metadata_and_attachments(good: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["info", str(good)]) == 0
    text = capsys.readouterr().out
    assert "duration:    1.900 s" in text
    assert f"{PREFIX}/vehicle/0/truth" in text and "swarm.VehicleTruth (json)" in text
    assert "mavlink.v2.frames (mavlink2)" in text
    assert "clock = lockstep" in text and "scenario.toml  application/toml  11 bytes" in text
    assert text.count(" 20  ") == 3  # three topics of 20 messages


def test_info_on_a_truncated_file_points_to_recovery(
    good: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(good.read_bytes()[:-200])
    assert main(["info", str(cut)]) == 1
    assert "--recover" in capsys.readouterr().err


def test_a_sound_file_passes_every_check(good: Path) -> None:
    d = doctor(good)
    assert d.ok, d.report()
    assert d.counts["messages"] == 60 and d.counts["index entries"] == 60 and d.counts["MAVLink frames"] == 20


def test_every_single_bit_flip_is_found(good: Path) -> None:
    """Each byte of an MCAP file is covered by a CRC (chunks, attachments, data section,
    summary) or is structure; flipping any bit must be reported."""
    data = good.read_bytes()
    rng = random.Random(3)
    bad = good.with_name("bad.mcap")
    for i in rng.sample(range(len(data)), 120):
        flipped = bytearray(data)
        flipped[i] ^= 1 << rng.randrange(8)
        bad.write_bytes(flipped)
        assert not doctor(bad).ok, f"a flip at byte {i} of {len(data)} went unnoticed"


def test_a_truncated_file_is_reported_and_recovered(
    good: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cut, fixed = tmp_path / "cut.mcap", tmp_path / "fixed.mcap"
    cut.write_bytes(good.read_bytes()[: len(good.read_bytes()) * 2 // 3])
    assert "structure" in doctor(cut).problems
    assert main(["doctor", str(cut)]) == 1
    assert main(["doctor", str(cut), "--recover", str(fixed)]) == 0
    out = capsys.readouterr().out
    assert "recovered (truncated source)" in out and out.rstrip().endswith(
        next(line for line in out.splitlines() if line.startswith(str(fixed))).split(": ", 1)[1]
    )
    assert doctor(fixed).ok


def _file_with(tmp_path: Path, writes: list[tuple[str, int, bytes]]) -> Path:

    path = tmp_path / "odd.mcap"

    def extra(rec: McapWriter) -> None:
        for topic, t, data in writes:
            rec.write(topic, t, data)

    write_swarm_file(path, extra=extra)
    return path


def test_time_going_back_and_a_wrong_payload_time_are_found(tmp_path: Path) -> None:
    truth = json.dumps(
        {
            "t_ns": 5,
            "position": [0, 0, 0],
            "velocity": [0, 0, 0],
            "attitude": [0, 0, 0],
            "armed": True,
            "mode": "x",
            "on_ground": False,
            "payload_kg": 0.0,
            "refused_datagrams": 0,
            "refused_frames": 0,
        }
    ).encode()
    d = doctor(_file_with(tmp_path, [(f"{PREFIX}/vehicle/0/truth", 100, truth)]))
    texts = " ".join(d.problems["time"])
    assert "log time goes back to 100 ns" in texts and "payload t_ns = 5" in texts


def test_a_payload_that_breaks_its_schema_is_found(tmp_path: Path) -> None:
    bad = json.dumps({"t_ns": 2_000_000_000, "position": [0, 0], "velocity": "fast"}).encode()
    d = doctor(_file_with(tmp_path, [(f"{PREFIX}/vehicle/0/truth", 2_000_000_000, bad)]))
    texts = " ".join(d.problems["schema"])
    assert "position: 2 items" in texts and "velocity: str where the schema has array" in texts
    assert "no 'armed'" in texts


def test_a_bad_mavlink_frame_is_found(tmp_path: Path) -> None:
    data = bytearray(frames(position(0, 1.0)))
    data[-1] ^= 0xFF  # the checksum
    d = doctor(_file_with(tmp_path, [(f"{PREFIX}/vehicle/0/mavlink/out", 2_000_000_000, bytes(data))]))
    assert any("MAVLink" in t for t in d.problems["schema"])


def test_mavlink_decoding_refuses_trailing_bytes() -> None:
    assert len(decode_strict(frames(position(0, 1.0), position(100, 2.0)))) == 2
    with pytest.raises(ValueError, match="after the last whole"):
        decode_strict(frames(position(0, 1.0)) + b"\xfd\x1c")


def test_json_schema_checks_types_lengths_and_required_fields() -> None:
    state = {
        "t_ns": 1,
        "id": 0,
        "position": [0.0, 1.0],
        "velocity": [0.0, 0.0],
        "altitude_m": 3,
        "remaining_m": 1.5,
        "phase": "flying",
        "command": [0.0, 0.0],
        "tick_ns": 1,
    }
    assert json_problems(state, AGENT_STATE) == []
    assert json_problems({**state, "id": True}, AGENT_STATE) == ["id: bool where the schema has integer"]
    assert json_problems({**state, "command": [0.0]}, AGENT_STATE) == ["command: 1 items"]
    assert json_problems({k: v for k, v in state.items() if k != "phase"}, AGENT_STATE) == ["payload: no 'phase'"]
