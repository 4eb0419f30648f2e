"""What a run records survives a failing recorder.

A recorder killed with SIGKILL loses nothing it had flushed, and its flush policy bounds what
it loses: every message of the reference run stamped more than LOSS_BOUND_S before the kill is in
the recovered recording, and nothing in it differs from the reference.

The kills come from the timeline (``action = "kill", process = "recorder"``), at random times
from a fixed seed; the run goes on, and the harness recovers the file when it ends. CI kills at
5 points; ``pytest -m long tests/test_recorder_kill.py`` at 20 more.

A recording that cannot be written (a full disk, a directory that is a file, too little free
space) fails the run before anything starts; a disk that fills during the run ends the recorder
with a clear error, which fails the run.
"""

from __future__ import annotations

import random
import shutil
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

import pytest

from agents.scenario import parse_scenario
from contracts import bus
from contracts.units import NS
from harness.recording.inspection import doctor, info
from harness.recording.reader import Recording
from harness.recording.recorder import EXIT_CANNOT_WRITE, RecorderConfig
from harness.run import command as run_cli
from harness.run.command import EXIT_CONFIG, RunOptions, run_scenario
from harness.run.ports import free_port
from harness.run.supervise import stop_process

SCENARIO = Path(__file__).resolve().parent.parent / "recordings" / "pace2.toml"
LOSS_BOUND_S = 1.0
"""The stated bound (docs/faults.md): the harness holds the clock while the file on disk lags
more than a flush interval (0.5 s) and 5 ticks behind it."""
CI_POINTS = [round(random.Random(16).uniform(0.5, 13.5), 1) for _ in range(5)]
LONG_POINTS = [round(random.Random(1616).uniform(0.5, 13.5), 1) for _ in range(20)]


def _run(out: Path, kill_at_s: float | None) -> int:
    text = SCENARIO.read_text()
    if kill_at_s is not None:
        text += f'\n[[timeline]]\naction = "kill"\nprocess = "recorder"\nat_s = {kill_at_s}\n'
    return run_scenario(parse_scenario(text, str(SCENARIO)), text, out, RunOptions(quiet=True))


def _topics(path: Path) -> dict[str, list[tuple[int, bytes]]]:
    out: dict[str, list[tuple[int, bytes]]] = defaultdict(list)
    with Recording(path) as rec:
        for m in rec.messages():
            out[m.topic].append((m.log_time_ns, m.data))
    return out


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> dict[str, list[tuple[int, bytes]]]:
    out = tmp_path_factory.mktemp("reference") / "ref.mcap"
    assert _run(out, None) == 0
    assert "delivery:    0 lost of" in info(out)
    return _topics(out)


def _check_killed_run(tmp: Path, kill_at_s: float, reference: dict) -> None:
    out = tmp / f"killed_{kill_at_s}.mcap"
    assert _run(out, kill_at_s) == 0  # the run goes on without its recorder
    assert out.with_name(out.name + ".killed").exists()
    assert doctor(out).ok, doctor(out).report()
    got = _topics(out)
    for topic, messages in got.items():
        assert messages == reference[topic][: len(messages)], f"{topic} differs from the reference"
    bound_ns = int((kill_at_s - LOSS_BOUND_S) * NS)
    for topic, messages in reference.items():
        wanted = [m for m in messages if m[0] <= bound_ns]
        assert got.get(topic, [])[: len(wanted)] == wanted, f"{topic}: lost more than {LOSS_BOUND_S} s before the kill"


@pytest.mark.slow
@pytest.mark.parametrize("kill_at_s", CI_POINTS)
def test_a_killed_recorder_keeps_all_but_the_last_second(
    kill_at_s: float, reference: dict[str, list[tuple[int, bytes]]], tmp_path: Path
) -> None:
    _check_killed_run(tmp_path, kill_at_s, reference)


@pytest.mark.long
@pytest.mark.parametrize("kill_at_s", LONG_POINTS)
def test_a_killed_recorder_at_20_more_points(
    kill_at_s: float, reference: dict[str, list[tuple[int, bytes]]], tmp_path: Path
) -> None:
    _check_killed_run(tmp_path, kill_at_s, reference)


# ----------------------------------------------------------------------------- a disk that fails
def test_a_recording_that_cannot_be_written_fails_before_anything_starts(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    text = SCENARIO.read_text()
    scenario = parse_scenario(text, str(SCENARIO))
    assert run_scenario(scenario, text, Path("/dev/full"), RunOptions(quiet=True)) == EXIT_CONFIG
    assert "cannot write the recording /dev/full: No space left on device" in capsys.readouterr().err
    a_file = tmp_path / "file"
    a_file.write_text("")
    assert run_scenario(scenario, text, a_file / "run.mcap", RunOptions(quiet=True)) == EXIT_CONFIG
    assert f"{a_file} is a file, not a directory" in capsys.readouterr().err
    assert not list(tmp_path.glob("*.logs"))  # nothing started


def test_too_little_free_space_refuses_the_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    usage = shutil.disk_usage(tmp_path)
    monkeypatch.setattr(run_cli.shutil, "disk_usage", lambda _: usage._replace(free=10 * 2**20))
    text = SCENARIO.read_text()
    out = tmp_path / "run.mcap"
    assert run_scenario(parse_scenario(text, str(SCENARIO)), text, out, RunOptions(quiet=True)) == EXIT_CONFIG
    assert f"only 10.0 MiB free in {tmp_path}: a run needs at least 64 MiB" in capsys.readouterr().err
    assert not out.exists()


def test_a_recorder_whose_disk_fills_mid_run_exits_with_a_clear_error() -> None:
    endpoint, keys = f"tcp/127.0.0.1:{free_port()}", bus.Keys("full")
    config = RecorderConfig(bus=endpoint, run="full", out=Path("/dev/full"))
    with bus.open_session(endpoint, router=True) as session:
        clock = bus.Publisher(session, keys.clock)
        proc = subprocess.Popen(
            [sys.executable, "-m", "harness.recording.recorder", *config.to_argv()], stderr=subprocess.PIPE, text=True
        )
        try:
            presence = bus.Presence(session, keys)
            while "recorder/0" not in presence.alive and proc.poll() is None:
                presence.update(0.2)
            t = 0
            while proc.poll() is None and t < 60 * NS:  # a minute of ticks is far more than a flush
                clock.put(t, b'{"t_ns":%d}' % t)
                t += NS // 10
                time.sleep(0.001)
            _, err = proc.communicate(timeout=30)
        finally:
            if proc.poll() is None:
                stop_process(proc)
    assert proc.returncode == EXIT_CANNOT_WRITE
    assert "recorder: cannot write /dev/full: No space left on device" in err
