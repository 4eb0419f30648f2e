"""ArduCopter SITL for the ``sitl`` tests: the binary ``ARDUPILOT_SITL`` names, one instance per
vehicle, each in its own directory (its eeprom.bin, logs) and homed where the scenario starts it.

Nothing of ArduPilot is in this project: build it yourself (docs/results.md says how it was
built here) and point ``ARDUPILOT_SITL`` at ``build/sitl/bin/arducopter``. Its parameter
defaults (``Tools/autotest/default_params/copter.parm``, which sets the frame) are found next to
the source tree, or where ``ARDUPILOT_SITL_DEFAULTS`` says.
"""

from __future__ import annotations

import os
import subprocess
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from harness.supervise import stop_process
from vehicles.geo import Home


def binary() -> tuple[Path, Path]:
    """The arducopter binary and its defaults file; the test is skipped without them."""
    named = os.environ.get("ARDUPILOT_SITL")
    if not named:
        pytest.skip("ARDUPILOT_SITL does not name an arducopter binary")
    path = Path(named)
    defaults = Path(
        os.environ.get("ARDUPILOT_SITL_DEFAULTS")
        or path.resolve().parents[3] / "Tools" / "autotest" / "default_params" / "copter.parm"
    )
    if not path.is_file() or not defaults.is_file():
        pytest.fail(f"ARDUPILOT_SITL={named}: no binary, or no defaults at {defaults}")
    return path, defaults


def tcp_port(instance: int) -> int:
    """SERIAL0 of instance ``-I N`` (SITL's 5760 + 10 N)."""
    return 5760 + 10 * instance


@contextmanager
def arducopter(instance: int, home: Home, workdir: Path, heading_deg: float = 0.0) -> Iterator[str]:
    """One SITL instance, up once it listens on SERIAL0; yields its URL (``tcpout://``)."""
    exe, defaults = binary()
    workdir.mkdir(parents=True, exist_ok=True)
    log = workdir / "arducopter.log"
    with open(log, "w") as sink:
        proc = subprocess.Popen(
            [str(exe), "--model", "quad", "--speedup", "1", f"-I{instance}", "--defaults", str(defaults)]
            + ["--home", f"{home.lat_deg!r},{home.lon_deg!r},{home.alt_m!r},{heading_deg!r}"],
            cwd=workdir,
            stdout=sink,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
    try:
        deadline = time.monotonic() + 30.0
        while f"SERIAL0 on TCP port {tcp_port(instance)}" not in log.read_text():
            assert proc.poll() is None and time.monotonic() < deadline, f"arducopter did not come up: {log}"
            time.sleep(0.1)  # a file has no event to wait on; SITL starts in about a second
        yield f"tcpout://127.0.0.1:{tcp_port(instance)}"
    finally:
        stop_process(proc)
