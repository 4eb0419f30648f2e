"""PX4 SITL for the ``px4`` tests: the ``px4_sitl_default`` build folder that ``PX4_SITL`` names,
one instance per vehicle, started as a run starts it (``harness.run.px4_sitl``).

Nothing of PX4 is in this project: build it yourself (CONTRIBUTING.md, docs/results.md) and point
``PX4_SITL`` at ``build/px4_sitl_default``. Without it the tests are skipped, as in CI, where the
PX4 persona of the emulator flies the same paths.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from harness.run import px4_sitl
from harness.run.firmware import wait_for_line
from harness.run.px4_sitl import Px4Sitl
from harness.run.supervise import Supervisor
from vehicles.autopilot.geo import Home


def build() -> Path:
    """The build folder ``PX4_SITL`` names; the test is skipped without it."""
    named = os.environ.get("PX4_SITL")
    if not named:
        pytest.skip("PX4_SITL does not name a px4_sitl_default build folder")
    return px4_sitl.checked_build(Path(named), 0)


@contextmanager
def px4(home: Home, workdir: Path, instance: int | None = None) -> Iterator[Px4Sitl]:
    """One PX4 SITL on SIH homed at ``home``, up once its offboard link is open; stopped after."""
    fw = Px4Sitl(0, px4_sitl.free_instances(1)[0] if instance is None else instance, build())
    spec = fw.process((home.lat_deg, home.lon_deg, home.alt_m), workdir)
    supervisor = Supervisor()
    try:
        supervisor.start(spec)
        assert spec.log_path is not None
        wait_for_line(spec.log_path, fw.up_line, lambda: _alive(supervisor))
        yield fw
    finally:
        supervisor.shutdown()


def _alive(supervisor: Supervisor) -> None:
    exits = supervisor.poll()
    assert not exits, f"PX4 exited: {exits}"
