"""Process replay: one agent fed its recorded inputs reproduces its recorded outputs exactly, in
lockstep and on the wall clock; another policy is measured against them."""

from __future__ import annotations

import io
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from harness.cli.main import main
from harness.recording.inspection import decode_strict, doctor
from harness.recording.process_replay import CapturedLink, compare, replay_agent
from harness.recording.reader import Recording
from tests.recordings import copy_changed, copy_with_one_change, position

ROOT = Path(__file__).resolve().parent.parent
CROSSING = ROOT / "recordings" / "crossing3.mcap"


@pytest.mark.parametrize("agent", [0, 1, 2])
def test_each_agent_of_a_lockstep_recording_replays_exactly(agent: int) -> None:
    replayed = replay_agent(CROSSING, agent)
    assert replayed.lockstep
    result = compare(replayed, CROSSING)
    assert result.equal, result.report()
    assert result.topics[f"agent/{agent}/state"].count_a == 101
    assert result.topics[f"vehicle/{agent}/mavlink/in"].count_b > 10  # commands, heartbeats, setpoints
    assert replayed.max_command_difference() == 0.0


def test_another_policy_is_reported_with_its_setpoints(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    out = tmp_path / "replayed.mcap"
    code = main(
        ["replay", str(CROSSING), "--process", "agent", "--id", "1", "--policy", "builtin:pace", "--out", str(out)]
    )
    text = capsys.readouterr().out
    assert code == 1
    assert "SET_POSITION_TARGET_LOCAL_NED.vx" in text and "agent/1/state" in text
    gap = float(text.split("commanded velocity: ")[1].split(" m/s")[0])
    assert gap > 0.5
    assert doctor(out).ok
    with Recording(out) as rec:
        assert set(rec.topics) == {"swarm/crossing3/agent/1/state", "swarm/crossing3/vehicle/1/mavlink/in"}


def test_the_recorded_policy_is_the_one_replayed(tmp_path: Path) -> None:
    """Replay runs the attached weights, not the bundled file: a recording whose attached policy
    was changed replays differently."""
    changed = tmp_path / "changed.mcap"
    with Recording(CROSSING) as rec:
        attachments = rec.attachments()
    original = attachments["policy/navigation.npz"].data
    weights = dict(np.load(io.BytesIO(original)))
    first = next(k for k in weights if weights[k].dtype.kind == "f" and weights[k].ndim == 2)
    weights[first] = weights[first] * 1.5
    buffer = io.BytesIO()
    np.savez(buffer, **weights)
    copy_changed(
        CROSSING, changed, lambda topic, t, data: data, attachments={"policy/navigation.npz": buffer.getvalue()}
    )
    assert compare(replay_agent(CROSSING, 0), CROSSING).equal
    assert not compare(replay_agent(changed, 0), changed).equal


def test_a_changed_input_changes_the_outputs(tmp_path: Path) -> None:
    """The tick message is an input: a target moved by 5 m at 6 s changes what agent 2 commands."""
    changed = tmp_path / "changed.mcap"

    def move(tick: dict) -> None:
        tick["target"][0] += 5.0

    copy_with_one_change(CROSSING, changed, "agent/2/tick", 6_000_000_000, move)
    result = compare(replay_agent(changed, 2), changed)
    assert {(d.topic, d.time_ns) for d in result.differences} >= {("agent/2/state", 6_000_000_000)}


def test_the_captured_link_numbers_frames_and_hands_them_out_once() -> None:
    link = CapturedLink(3, 191)
    link.send(position(0, 1.0))
    link.send(position(100, 2.0))
    data = link.take()
    assert link.take() == b""
    frames = decode_strict(data)
    assert [f.get_seq() for f in frames] == [0, 1] and {f.get_srcSystem() for f in frames} == {3}


WALL_CLOCK = ROOT / "recordings" / "wall" / "realtime2.mcap"
_regenerated: list[Path] = []


@pytest.fixture
def wall_clock_recording(update_refs: bool, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A flight on the wall clock, kept as a reference: today's agent code must replay what the
    agents did then. With --update-refs it is flown again (once) and replaces the reference."""
    if update_refs and not _regenerated:
        out = tmp_path_factory.mktemp("wall") / WALL_CLOCK.name
        done = subprocess.run(
            [
                sys.executable,
                "-m",
                "harness.cli",
                "run",
                str(WALL_CLOCK.with_suffix(".toml")),
                "--out",
                str(out),
                "--quiet",
            ],
            capture_output=True,
            text=True,
            timeout=240,
        )
        assert done.returncode == 0, done.stderr
        shutil.copyfile(out, WALL_CLOCK)
        _regenerated.append(WALL_CLOCK)
    assert WALL_CLOCK.exists(), "no wall-clock reference: pytest tests/test_process_replay.py --update-refs"
    return WALL_CLOCK


@pytest.mark.parametrize("agent", [0, 1])
def test_an_agent_of_a_wall_clock_recording_replays_decision_by_decision(
    wall_clock_recording: Path, agent: int
) -> None:
    assert doctor(wall_clock_recording).ok
    replayed = replay_agent(wall_clock_recording, agent)
    assert not replayed.lockstep
    result = compare(replayed, wall_clock_recording)
    assert result.equal, result.report()
    assert result.topics[f"agent/{agent}/state"].count_a > 20


def test_an_agent_that_is_not_there_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(CROSSING), "--process", "agent", "--id", "7"]) == 2
    assert "agents 0..2" in capsys.readouterr().err
