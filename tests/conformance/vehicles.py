"""The autopilots a dialogue speaks with: the emulator's personas (in CI), PX4 SITL and
ArduCopter SITL (with the firmware: ``PX4_SITL``, ``ARDUPILOT_SITL``)."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from contracts.geo import Home
from harness.run.ports import free_udp_port
from harness.run.supervise import stop_process


@contextmanager
def persona(name: str, log: Path) -> Iterator[str]:
    """An emulated vehicle with the persona ``name`` (``px4`` or ``ardupilot``), homed at PX4
    SITL's home; yields the URL its dialogue listens at."""
    port = free_udp_port()
    argv = [sys.executable, "-m", "vehicles", "--persona", name, "--bind", f"127.0.0.1:{free_udp_port()}"]
    with open(log, "w") as sink:
        proc = subprocess.Popen(
            [*argv, "--target", f"127.0.0.1:{port}"], stdout=sink, stderr=subprocess.STDOUT, start_new_session=True
        )
    try:
        yield f"udpin://127.0.0.1:{port}"
    finally:
        stop_process(proc)


@contextmanager
def firmware(family: str, workdir: Path) -> Iterator[str]:
    """PX4 SITL on SIH, or ArduCopter SITL on its own quad, homed at PX4 SITL's home; yields the
    URL of its link (skipped without the firmware)."""
    if family == "px4":
        from tests.px4 import px4

        with px4(Home(), workdir / "px4") as fw:
            yield fw.url.url
    else:
        from harness.run.firmware import free_instances
        from tests.sitl import arducopter

        with arducopter(free_instances(1)[0], Home(), workdir / "arducopter") as url:
            yield url
