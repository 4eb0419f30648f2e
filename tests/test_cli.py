"""The ``swarm`` command line and the README's main command."""

from __future__ import annotations

import subprocess
import sys

from harness import __version__


def swarm(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "harness.cli", *args], capture_output=True, text=True,
                          timeout=timeout)


def test_version() -> None:
    out = swarm("--version")
    assert out.returncode == 0 and __version__ in out.stdout


def test_demo_flies_and_lands() -> None:
    out = swarm("demo")
    assert out.returncode == 0, out.stdout + out.stderr
    assert "[demo] success" in out.stdout
    assert "landed and disarmed" in out.stdout


def test_vehicle_subcommand_validates_its_arguments() -> None:
    out = swarm("vehicle", "--id", "999")
    assert out.returncode == 2 and "id must be in 0..253" in out.stderr
