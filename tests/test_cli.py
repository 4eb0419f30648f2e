"""The ``swarm`` command line and the README's main command."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from contracts import __version__


def swarm(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "harness.cli", *args], capture_output=True, text=True, timeout=timeout)


def test_version() -> None:
    out = swarm("--version")
    assert out.returncode == 0 and __version__ in out.stdout


def test_the_readme_main_command_runs_the_demo_scenario_to_success(tmp_path: Path) -> None:
    out = subprocess.run(
        [sys.executable, "-m", "harness.cli", "run", "--quiet"],
        capture_output=True,
        text=True,
        timeout=240,
        cwd=tmp_path,
    )  # as `swarm run`, in a fresh directory
    assert out.returncode == 0, out.stdout + out.stderr
    assert out.stdout.startswith("SUCCESS: high_speed")
    assert (tmp_path / "runs" / "high_speed.mcap").stat().st_size > 10_000


def test_run_rejects_bad_options_before_starting(tmp_path: Path) -> None:
    for bad in (["--duration", "-1"], ["--group", "0"], ["--realtime", "--group", "2"], ["no_such_scenario"]):
        out = subprocess.run(
            [sys.executable, "-m", "harness.cli", "run", *bad], capture_output=True, text=True, timeout=60, cwd=tmp_path
        )
        assert out.returncode == 2, (bad, out.stderr)
        assert not (tmp_path / "runs").exists() or not any((tmp_path / "runs").iterdir()), bad


@pytest.mark.slow  # > 15 s; .ci/run runs it, plain pytest does not
def test_demo_flies_and_lands() -> None:
    out = swarm("demo")
    assert out.returncode == 0, out.stdout + out.stderr
    assert "[demo] success" in out.stdout
    assert "landed and disarmed" in out.stdout


def test_vehicle_subcommand_validates_its_arguments() -> None:
    out = swarm("vehicle", "--id", "999")
    assert out.returncode == 2 and "id must be in 0..253" in out.stderr
