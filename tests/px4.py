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

from contracts.geo import Home
from harness.run import px4_sitl
from harness.run.firmware import wait_for_line
from harness.run.px4_sitl import Px4Sitl
from harness.run.supervise import Supervisor


def build() -> Path:
    """The build folder ``PX4_SITL`` names; the test is skipped without it."""
    named = os.environ.get("PX4_SITL")
    if not named:
        pytest.skip("PX4_SITL does not name a px4_sitl_default build folder")
    return px4_sitl.checked_build(Path(named), 0)


@contextmanager
def px4(
    home: Home, workdir: Path, instance: int | None = None, physics: str = px4_sitl.SIH, options: tuple[str, ...] = ()
) -> Iterator[Px4Sitl]:
    """One PX4 SITL homed at ``home`` on SIH, or on the identified model (``physics = "model"``,
    its physics process given ``options`` too), up once its offboard link is open; stopped after."""
    fw = Px4Sitl(0, px4_sitl.free_instances(1)[0] if instance is None else instance, build(), physics)
    at = (home.lat_deg, home.lon_deg, home.alt_m)
    specs = [(fw.process(at, workdir), fw.up_line)]
    if physics == px4_sitl.MODEL:
        specs.insert(
            0, (fw.hil_physics(at, list(options), workdir.with_name(workdir.name + "_physics.log")), px4_sitl.HIL_UP)
        )
    supervisor = Supervisor()
    try:
        for spec, up in specs:
            supervisor.start(spec)
            assert spec.log_path is not None
            wait_for_line(spec.log_path, up, lambda: _alive(supervisor))
        yield fw
    finally:
        supervisor.shutdown()


def _alive(supervisor: Supervisor) -> None:
    exits = supervisor.poll()
    assert not exits, f"PX4 exited: {exits}"
