"""ArduCopter SITL for the ``sitl`` tests: the binary ``ARDUPILOT_SITL`` names, one instance per
vehicle, each in its own directory (its eeprom.bin, logs) and homed where the scenario starts it.

Nothing of ArduPilot is in this project: build it yourself (docs/results.md says how it was
built here) and point ``ARDUPILOT_SITL`` at ``build/sitl/bin/arducopter``. Its parameter
defaults (``Tools/autotest/default_params/copter.parm``, which sets the frame) are found next to
the source tree, or where ``ARDUPILOT_SITL_DEFAULTS`` says.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from contracts.geo import Home
from harness.run.supervise import stop_process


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
def arducopter(
    instance: int, home: Home, workdir: Path, heading_deg: float = 0.0, model: str = "quad", speedup: float = 1.0
) -> Iterator[str]:
    """One SITL instance, up once it listens on SERIAL0; yields its URL (``tcpout://``).
    ``model``: SITL's own physics (``quad``) or ``JSON:127.0.0.1`` (``json_physics`` first)."""
    exe, defaults = binary()
    workdir.mkdir(parents=True, exist_ok=True)
    log = workdir / "arducopter.log"
    with open(log, "w") as sink:
        proc = subprocess.Popen(
            [str(exe), "--model", model, "--speedup", repr(speedup), f"-I{instance}", "--defaults", str(defaults)]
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


@contextmanager
def json_physics(instance: int, *options: str) -> Iterator[list[str]]:
    """The identified model as the physics of SITL instance ``instance`` (``vehicles --backend
    ardupilot-json``), up once it says it listens; yields the list its output lines join when it
    has stopped (the last counts its frames)."""
    argv = [sys.executable, "-m", "vehicles", "--backend", "ardupilot-json", f"--instance={instance}", *options]
    proc = subprocess.Popen(argv, stderr=subprocess.PIPE, text=True, start_new_session=True)
    said: list[str] = []
    try:
        assert proc.stderr is not None
        said.append(proc.stderr.readline())  # its first line, once it listens ("" if it died)
        assert "physics on udp" in said[0], said[0] + proc.stderr.read()
        yield said
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)  # it stops and says what it counted
        try:
            said.extend(proc.communicate(timeout=30)[1].splitlines())
        finally:
            stop_process(proc)


@dataclass
class GuidedFlight:
    """What ``fly_guided`` saw: LOCAL_POSITION_NED samples (firmware time s, north, east, down, vn,
    ve, vd) and when each phase began (firmware time)."""

    samples: list[tuple[float, ...]] = field(default_factory=list)
    phases: dict[str, float] = field(default_factory=dict)
    firmware_s: float = 0.0
    """The firmware's own clock at the end (time_boot_ms)."""
    disarmed_in: str = ""
    """The mode it was in when it disarmed itself (ArduCopter's land detector disarms in LAND)."""


def fly_guided(url: str, altitude_m: float = 10.0, north_mps: float = 2.0, north_s: float = 10.0) -> GuidedFlight:
    """Arm ArduCopter in GUIDED, take off to ``altitude_m``, fly ``north_mps`` north for
    ``north_s`` (velocity setpoints at 10 Hz of firmware time), land and wait until it disarms."""
    from pymavlink import mavutil

    link = mavutil.mavlink_connection(url.replace("tcpout://", "tcp:"), source_system=250, retries=100)
    link.wait_heartbeat(timeout=60)
    m = link.mav
    m.request_data_stream_send(link.target_system, link.target_component, 0, 20, 1)
    flight = GuidedFlight()

    def now() -> float:
        return flight.firmware_s

    def pump(timeout_s: float = 1.0) -> None:
        msg = link.recv_match(blocking=True, timeout=timeout_s)
        if msg is None:
            return
        if msg.get_type() in ("SYSTEM_TIME", "ATTITUDE", "LOCAL_POSITION_NED") and hasattr(msg, "time_boot_ms"):
            flight.firmware_s = max(flight.firmware_s, msg.time_boot_ms / 1000.0)
        if msg.get_type() == "LOCAL_POSITION_NED":
            flight.samples.append((msg.time_boot_ms / 1000.0, msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz))

    def until(done: Callable[[], bool], what: str, limit_s: float, every: Callable[[], None] | None = None) -> None:
        deadline = time.monotonic() + limit_s
        while not done():
            assert time.monotonic() < deadline, f"ArduCopter: not {what} in {limit_s:g} s"
            if every is not None:
                every()
            pump(0.2)

    def z() -> float:
        return flight.samples[-1][3] if flight.samples else 0.0

    guided, land = 4, 9  # ArduCopter's custom modes
    asked = [0.0]

    def arm() -> None:  # pre-arm checks refuse for tens of seconds: ask again every second
        if time.monotonic() - asked[0] > 1.0:
            asked[0] = time.monotonic()
            link.set_mode(guided)
            link.arducopter_arm()

    until(lambda: link.motors_armed() and link.flightmode == "GUIDED", "armed in GUIDED", 180, arm)
    flight.phases["armed"] = now()
    m.command_long_send(link.target_system, link.target_component, 22, 0, 0, 0, 0, 0, 0, 0, altitude_m)
    until(lambda: -z() > altitude_m - 0.5, f"at {altitude_m:g} m", 60)
    flight.phases["north"] = now()
    velocity_only = 0b0000_1101_1100_0111

    def north() -> None:
        m.set_position_target_local_ned_send(0, link.target_system, link.target_component, 1, velocity_only,
                                             0, 0, 0, north_mps, 0, 0, 0, 0, 0, 0, 0)  # fmt: skip

    start = flight.phases["north"]
    until(lambda: now() - start >= north_s, f"flown north {north_s:g} s", 4 * north_s + 30, north)
    flight.phases["land"] = now()
    link.set_mode(land)
    until(lambda: not link.motors_armed(), "landed and disarmed", 120)
    flight.phases["disarmed"] = now()
    flight.disarmed_in = link.flightmode
    link.close()
    return flight
