"""PX4 SITL for the ``px4`` tests: the ``px4_sitl_default`` build folder that ``PX4_SITL`` names,
one instance per vehicle, started as a run starts it (``harness.run.px4_sitl``).

Nothing of PX4 is in this project: build it yourself (CONTRIBUTING.md, docs/results.md) and point
``PX4_SITL`` at ``build/px4_sitl_default``. Without it the tests are skipped, as in CI, where the
PX4 persona of the emulator flies the same paths.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from contracts.geo import Home
from harness.run import px4_sitl
from harness.run.firmware import wait_for_line
from harness.run.px4_sitl import Px4Sitl
from harness.run.supervise import Supervisor
from tests.sitl import GuidedFlight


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


OFFBOARD_MODE = 6
"""PX4's main mode OFFBOARD (``custom_mode >> 16``), set with MAV_CMD_DO_SET_MODE."""
POSITION_ONLY, VELOCITY_ONLY = 0b0000_1111_1111_1000, 0b0000_1111_1100_0111
"""SET_POSITION_TARGET_LOCAL_NED type masks."""


def fly_offboard(url: str, altitude_m: float = 10.0, north_mps: float = 2.0, north_s: float = 10.0) -> GuidedFlight:
    """What a companion computer flies first with PX4: setpoints streaming, OFFBOARD, arm, climb to
    ``altitude_m`` on a position setpoint and hold 3 s, ``north_mps`` north for ``north_s`` on
    velocity setpoints (20 Hz), LAND, until it disarms itself. Samples and phases on PX4's clock."""
    from pymavlink import mavutil

    link = mavutil.mavlink_connection(url.replace("udpin://", "udpin:"), source_system=250)
    link.wait_heartbeat(timeout=60)
    m = link.mav
    m.command_long_send(link.target_system, link.target_component, 511, 0, 32, 50_000, 0, 0, 0, 0, 0)
    flight = GuidedFlight()
    setpoint = [POSITION_ONLY, 0.0, 0.0, -altitude_m, 0.0]
    sent = [0.0]

    def pump() -> None:
        if time.monotonic() - sent[0] >= 0.05:
            sent[0] = time.monotonic()
            mask, x, y, z, vx = setpoint
            m.set_position_target_local_ned_send(0, link.target_system, link.target_component, 1, int(mask),
                                                 x, y, z, vx, 0, 0, 0, 0, 0, 0, 0)  # fmt: skip
        msg = link.recv_match(blocking=True, timeout=0.05)
        if msg is not None and msg.get_type() == "LOCAL_POSITION_NED":
            flight.firmware_s = msg.time_boot_ms / 1000.0
            flight.samples.append((flight.firmware_s, msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz))

    def until(done: Callable[[], bool], what: str, limit_s: float, every: Callable[[], None] | None = None) -> None:
        deadline = time.monotonic() + limit_s
        while not done():
            assert time.monotonic() < deadline, f"PX4: not {what} in {limit_s:g} s"
            if every is not None:
                every()
            pump()

    asked = [0.0]

    def offboard_and_arm() -> None:  # PX4 refuses to arm until its estimator has settled: ask every second
        if time.monotonic() - asked[0] > 1.0:
            asked[0] = time.monotonic()
            m.command_long_send(link.target_system, link.target_component, 176, 0, 1, OFFBOARD_MODE, 0, 0, 0, 0, 0)
            m.command_long_send(link.target_system, link.target_component, 400, 0, 1, 0, 0, 0, 0, 0, 0)

    def z() -> float:
        return flight.samples[-1][3] if flight.samples else 0.0

    until(lambda: link.motors_armed() and (link.messages["HEARTBEAT"].custom_mode >> 16) & 0xFF == OFFBOARD_MODE,
          "armed in OFFBOARD", 120, offboard_and_arm)  # fmt: skip
    flight.phases["armed"] = flight.firmware_s
    until(lambda: -z() > altitude_m - 0.3, f"at {altitude_m:g} m", 60)
    climbed = flight.firmware_s
    until(lambda: flight.firmware_s - climbed >= 3.0, "held", 30)
    flight.phases["north"] = start = flight.firmware_s
    setpoint[:] = [VELOCITY_ONLY, 0.0, 0.0, 0.0, north_mps]
    until(lambda: flight.firmware_s - start >= north_s, f"flown north {north_s:g} s", 4 * north_s + 30)
    flight.phases["land"] = flight.firmware_s
    m.command_long_send(link.target_system, link.target_component, 21, 0, 0, 0, 0, 0, 0, 0, 0)
    until(lambda: not link.motors_armed(), "landed and disarmed", 120)
    flight.phases["disarmed"] = flight.firmware_s
    link.close()
    return flight
