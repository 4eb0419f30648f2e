"""The golden recordings: each is re-run from the file alone and must not differ.

``recordings/<name>.toml`` is a scenario, ``recordings/<name>.mcap`` its reference recording.
A difference means the software now flies that scenario differently: find out why, and if the
change is intended, regenerate the references on purpose and commit them:

    pytest tests/test_golden.py --update-refs
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from agents.scenario import load_scenario
from harness.recording.diff import diff
from harness.recording.inspection import doctor
from harness.recording.reader import recorded_run
from harness.run.command import RunOptions, run_scenario
from harness.run.rerun import rerun_into
from tests.recordings import copy_with_one_change, write_swarm_file

RECORDINGS = Path(__file__).resolve().parent.parent / "recordings"
GOLDEN = sorted(p.stem for p in RECORDINGS.glob("*.toml"))
_regenerated: set[str] = set()
"""With --update-refs: the references made in this session (each once)."""


def regenerate(name: str, tmp_path: Path) -> None:
    """Run the scenario file into a new reference (its logs stay in the temporary directory)."""
    scenario_file = RECORDINGS / f"{name}.toml"
    out = tmp_path / "reference" / f"{name}.mcap"
    code = run_scenario(load_scenario(scenario_file), scenario_file.read_text(), out, RunOptions(quiet=True))
    assert code == 0
    shutil.copyfile(out, RECORDINGS / f"{name}.mcap")


@pytest.fixture(params=GOLDEN)
def golden(request: pytest.FixtureRequest, update_refs: bool, tmp_path: Path) -> Path:
    name = request.param
    if update_refs and name not in _regenerated:
        regenerate(name, tmp_path)
        _regenerated.add(name)
    path = RECORDINGS / f"{name}.mcap"
    assert path.exists(), f"no reference for {name}: pytest tests/test_golden.py --update-refs"
    return path


def test_there_are_golden_recordings() -> None:
    assert {"crossing3", "pace2"} <= set(GOLDEN)


def test_a_golden_recording_is_sound_and_matches_its_scenario_file(golden: Path) -> None:
    assert doctor(golden).ok, doctor(golden).report()
    assert recorded_run(golden).text == golden.with_suffix(".toml").read_text(), (
        "the scenario file changed after its reference was made: pytest tests/test_golden.py --update-refs"
    )


def test_a_golden_recording_reruns_without_a_difference(golden: Path, tmp_path: Path) -> None:
    result = rerun_into(recorded_run(golden), golden, tmp_path / "again.mcap")
    assert not isinstance(result, int), f"the re-run failed with exit code {result}"
    assert result.equal, result.report()


def swarm(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "harness.cli", *args], capture_output=True, text=True, timeout=300)


def test_rerun_finds_a_tampered_recording(tmp_path: Path) -> None:
    """The command, end to end: a recording with one vehicle's truth moved by 1 cm at one tick
    re-runs into the untouched flight, which rerun reports (exit 1) with the field."""
    tampered = tmp_path / "tampered.mcap"

    def move(truth: dict) -> None:
        truth["position"][1] += 0.01

    copy_with_one_change(RECORDINGS / "pace2.mcap", tampered, "vehicle/1/truth", 3_000_000_000, move)
    done = swarm("rerun", str(tampered), "--full-diff", str(tmp_path / "diff.jsonl"))
    assert done.returncode == 1, done.stdout + done.stderr
    assert "DIFFERENT: 1 differences in 1 topics" in done.stdout
    assert "vehicle/1/truth #30 @ 3.000 s position[1]:" in done.stdout
    assert len((tmp_path / "diff.jsonl").read_text().splitlines()) == 1


def test_another_seed_gives_another_flight(tmp_path: Path) -> None:
    golden = RECORDINGS / "crossing3.mcap"
    other = tmp_path / "other.mcap"
    done = swarm("run", str(golden.with_suffix(".toml")), "--seed", "12", "--out", str(other), "--quiet")
    assert done.returncode == 0, done.stderr
    result = diff(golden, other)
    assert not result.equal
    moved = {d.topic for d in result.differences}
    assert {"vehicle/0/truth", "agent/0/state", "vehicle/0/mavlink/out", "metadata/run"} <= moved


def test_a_wall_clock_recording_is_not_rerun(tmp_path: Path) -> None:
    path = tmp_path / "wall.mcap"
    write_swarm_file(path, clock="realtime")
    done = swarm("rerun", str(path))
    assert done.returncode == 2 and "--process agent" in done.stderr
