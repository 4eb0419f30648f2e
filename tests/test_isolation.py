"""Runs on one machine at the same time never hear each other: each has its own router on its own
port, its own UDP ports, and clients that connect to their router only (no scouting). Two runs of
the same scenario (the same key prefix, even) and a third of another, all at once, each equal to
its golden solo run."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from harness.recording.diff import DEFAULT_IGNORE, EXACT, diff

RECORDINGS = Path(__file__).resolve().parent.parent / "recordings"


@pytest.mark.slow
def test_three_runs_at_once_are_each_their_solo_run(tmp_path: Path) -> None:
    names = ("pace2", "pace2", "crossing3")
    outs = [tmp_path / f"{i}_{name}.mcap" for i, name in enumerate(names)]
    procs = [
        subprocess.Popen(
            [
                sys.executable,
                "-m",
                "harness.cli",
                "run",
                str(RECORDINGS / f"{name}.toml"),
                "--out",
                str(out),
                "--quiet",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        for name, out in zip(names, outs)
    ]
    try:
        errors = [p.communicate(timeout=400)[1] for p in procs]
    finally:
        for p in procs:
            p.kill()
            p.wait()
    assert [p.returncode for p in procs] == [0, 0, 0], [e[-1500:] for e in errors]
    for name, out in zip(names, outs):
        result = diff(RECORDINGS / f"{name}.mcap", out, EXACT, DEFAULT_IGNORE)
        assert result.equal, result.report()
