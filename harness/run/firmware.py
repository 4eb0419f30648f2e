"""Real firmware that a run starts itself: ArduCopter SITL flying the identified model, and PX4
SITL on its own physics (``harness.run.px4_sitl``). ``firmware_vehicles`` gives each firmware
vehicle of a scenario its binary and instance; each names its processes in start order, each
with the line it logs once it is up.

A scenario vehicle with ``firmware = "ardupilot-sitl"`` is two processes: its physics, ``python -m
vehicles --backend ardupilot-json --instance I`` (the identified model, with the scenario's
wind, gusts, noise and payload), and ``arducopter --model JSON:127.0.0.1 -I I`` homed at the
vehicle's start. The firmware steps only when the physics answers its frame, so it runs in
lockstep with the model. Its agent flies it over MAVLink at ``tcpout://127.0.0.1:5760+10 I``
(SERIAL0) as it flies any autopilot (issue 8's external-vehicle path): on the wall clock, or in
lockstep, where the physics holds the firmware at every tick of the run's clock
(``vehicles.firmware_physics.ardupilot_json.TickGate``).

Each vehicle gets its own instance number I, whose ports (SITL's 5760 + 10 I and the JSON
physics' 9002 + 10 I, and the ports beside them) are free when the run is planned.
"""

from __future__ import annotations

import shutil
import socket
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

from contracts.errors import ConfigError, ProcessError
from contracts.mavlink_url import MavlinkUrl, parse_url
from harness.run import px4_sitl
from harness.run.ports import is_free
from harness.run.px4_sitl import Px4Sitl
from harness.run.supervise import ProcessSpec
from vehicles.autopilot.telemetry import EPOCH_US

KIND = "ardupilot-sitl"

SERIAL0_BASE, JSON_BASE = 5760, 9002
"""SITL instance I serves MAVLink on TCP 5760 + 10 I (and 5762, 5763 + 10 I), and sends its servo
frames to UDP 9002 + 10 I (and takes them back on 9003 + 10 I)."""
PHYSICS = (sys.executable, "-m", "vehicles", "--backend", "ardupilot-json")
LOCKSTEP_SPEEDUP = "1000"
"""SITL's ``--speedup`` on the run's clock: no pacing of its own (the physics holds it at each tick)."""
LOCKSTEP_START_TIME = str(EPOCH_US // 1_000_000)
"""SITL's ``--start-time`` on the run's clock, Unix seconds: its simulated GPS's UTC (GPS week and
time of week, the RTC it sets) is this plus the firmware's time, not the wall clock's at its start
(SITL's default); the emulated vehicles' SYSTEM_TIME epoch."""
GRIPPER_OUTPUT = 9
"""The servo output of every firmware vehicle's gripper (SERVO9_FUNCTION = 28): the agent's
DO_GRIPPER release (a timeline's drop_payload) moves it, and its physics drops the payload."""
EXTRA_PARAMETERS = {"GRIP_ENABLE": 1, "GRIP_TYPE": 1, f"SERVO{GRIPPER_OUTPUT}_FUNCTION": 28}
"""What the run adds to SITL's defaults: a servo gripper (GRIP_TYPE 1) on ``GRIPPER_OUTPUT``."""
LOCKSTEP_PARAMETERS = {"LOG_BACKEND_TYPE": 0}
"""What a lockstep run adds: no dataflash log. Its writer is SITL's one thread beside the main
loop (``log_io``), on the wall clock; the main loop takes the log file's lock with a timeout
(``AP_Logger_File::start_new_log`` as it arms), and a timed wait in SITL's main thread steps the
simulation (``Semaphore::take``: ``delay_microseconds`` runs frames), so a busy machine would move
the firmware's frames. Without a backend the thread has nothing to write and takes no lock. The
run's recording has the firmware's MAVLink and the physics; docs/architecture.md, "Firmware in
lockstep, bit for bit"."""
LOCKSTEP_ENV = (("GLIBC_TUNABLES", "glibc.cpu.hwcaps=-AVX2,-FMA,-FMA4"),)
"""The firmware's environment on the run's clock: glibc's libm takes its generic variants of
``sinf``, ``expf``, ``atan2f`` and the rest, not the FMA ones it picks where the CPU has FMA, so
the firmware's bits do not depend on that (the same flight bit for bit either way on this VM:
docs/architecture.md, "Firmware in lockstep, bit for bit")."""
PHYSICS_UP = "physics on udp"
"""What the physics process logs once it listens (``vehicles.firmware_physics.ardupilot_json.main``)."""
MAX_INSTANCE = 250
UP_S = 60.0
"""How long a firmware may take to listen on SERIAL0 after it starts."""
DEFAULTS = Path("Tools") / "autotest" / "default_params" / "copter.parm"
"""The parameter defaults SITL boots with (the frame, among them), next to the firmware's source tree."""


@dataclass(frozen=True)
class FirmwareBinaries:
    """Where a run finds the firmware of the vehicles whose entry names none (``firmware_path``):
    ``swarm run --firmware`` / ``--px4``, else ``$ARDUPILOT_SITL`` / ``$PX4_SITL``."""

    ardupilot_sitl: Path | None = None
    """ArduCopter SITL's binary (``build/sitl/bin/arducopter`` of its source tree)."""
    px4_sitl: Path | None = None
    """PX4's ``px4_sitl_default`` build folder."""


@dataclass(frozen=True)
class ArduPilotSitl:
    """One scenario vehicle that the run starts as ArduCopter SITL on the identified model."""

    index: int
    instance: int
    """SITL's ``-I``: its ports."""
    binary: Path
    defaults: Path

    kind: ClassVar[str] = KIND

    @property
    def url(self) -> MavlinkUrl:
        return parse_url(f"tcpout://127.0.0.1:{SERIAL0_BASE + 10 * self.instance}")

    def physics(self, options: list[str], log: Path) -> ProcessSpec:
        """The physics process: ``options`` are the scenario's wind, noise, payload and seed for it."""
        argv = (*PHYSICS, f"--instance={self.instance}", f"--gripper={GRIPPER_OUTPUT}", *options)
        return ProcessSpec(f"physics/{self.index}", argv, log)

    def firmware(self, home: tuple[float, float, float], workdir: Path, lockstep: bool = False) -> ProcessSpec:
        """The firmware, homed at ``home`` (lat, lon, alt), its eeprom and logs in ``workdir``, its
        output in ``workdir.log``; in ``lockstep`` as fast as its physics lets it (the run's clock
        paces it), with the run's fixed UTC, its eeprom wiped, no dataflash log and libm's generic
        variants (what a re-run must find the same, on any x86-64), else at real time."""
        lat, lon, alt = home
        workdir.mkdir(parents=True, exist_ok=True)
        extra = (workdir / "swarm.parm").resolve()  # SITL runs in workdir
        parameters = EXTRA_PARAMETERS | (LOCKSTEP_PARAMETERS if lockstep else {})
        extra.write_text("".join(f"{name} {value}\n" for name, value in parameters.items()))
        if lockstep:  # nothing of an earlier run into the same folder: its terrain tiles (the eeprom: --wipe)
            shutil.rmtree(workdir / "terrain", ignore_errors=True)
        argv = (
            str(self.binary),
            "--model",
            "JSON:127.0.0.1",
            "--speedup",
            LOCKSTEP_SPEEDUP if lockstep else "1",
            *(("--start-time", LOCKSTEP_START_TIME, "--wipe") if lockstep else ()),
            f"-I{self.instance}",
            "--defaults",
            f"{self.defaults},{extra}",
            "--home",
            f"{lat!r},{lon!r},{alt!r},0",
        )
        env = LOCKSTEP_ENV if lockstep else ()
        return ProcessSpec(f"firmware/{self.index}", argv, workdir.with_suffix(".log"), cwd=workdir, env=env)

    @property
    def up_line(self) -> str:
        """What the firmware logs once it listens on SERIAL0."""
        return f"SERIAL0 on TCP port {SERIAL0_BASE + 10 * self.instance}"


FirmwareVehicle = ArduPilotSitl | Px4Sitl
"""A vehicle that the run starts as firmware, of one of the kinds a scenario can name."""


def wait_for_line(log: Path, line: str, check: Callable[[], None], limit_s: float = UP_S) -> None:
    """Until ``line`` is in the log (what a process says once it is up: the only event SITL gives);
    ``check`` raises when the run must stop waiting (a child exited, an interrupt), and
    ``ProcessError`` names the log after ``limit_s``."""
    deadline = time.monotonic() + limit_s
    while not (log.is_file() and line in log.read_text(errors="replace")):
        check()
        if time.monotonic() > deadline:
            raise ProcessError(f"not up after {limit_s:g} s (no {line!r}): {log}")
        time.sleep(0.1)  # a file has no event to wait on; SITL listens within about a second


def firmware_vehicles(
    kinds: dict[int, str],
    paths: dict[int, Path | None],
    binaries: FirmwareBinaries,
    physics: dict[int, str] | None = None,
) -> tuple[FirmwareVehicle, ...]:
    """The firmware vehicles (index -> kind) with their binaries (their own ``firmware_path``,
    else ``binaries``'s), what each flies (``physics``: index -> ``sih`` or ``model``, PX4's SIH
    where none is given) and free instance numbers, each kind counting its own."""
    ardupilot = [i for i, kind in kinds.items() if kind == KIND]
    px4 = [i for i, kind in kinds.items() if kind == px4_sitl.KIND]
    out: list[FirmwareVehicle] = []
    for i, instance in zip(ardupilot, free_instances(len(ardupilot)) if ardupilot else []):
        binary = _ardupilot_binary(i, paths.get(i) or binaries.ardupilot_sitl)
        defaults = binary.resolve().parents[3] / DEFAULTS
        if not defaults.is_file():
            raise ConfigError(f"vehicles[{i}]: no SITL defaults at {defaults} (the source tree of {binary})")
        out.append(ArduPilotSitl(i, instance, binary, defaults))
    for i, instance in zip(px4, px4_sitl.free_instances(len(px4)) if px4 else []):
        build = paths.get(i) or binaries.px4_sitl
        if build is None:
            raise ConfigError(f"vehicles[{i}] is PX4 SITL firmware: set PX4_SITL or firmware_path (its build folder)")
        out.append(Px4Sitl(i, instance, px4_sitl.checked_build(build, i), (physics or {}).get(i, px4_sitl.SIH)))
    return tuple(sorted(out, key=lambda fw: fw.index))


def _ardupilot_binary(i: int, binary: Path | None) -> Path:
    if binary is None:
        raise ConfigError(f"vehicles[{i}] is ArduPilot SITL firmware: set ARDUPILOT_SITL or firmware_path")
    if not binary.is_file():
        raise ConfigError(f"vehicles[{i}]: no firmware binary at {binary}")
    return binary


def free_instances(count: int) -> list[int]:
    """``count`` SITL instance numbers whose MAVLink and physics ports are free now."""
    found: list[int] = []
    for instance in range(MAX_INSTANCE + 1):
        if len(found) == count:
            break
        tcp = [SERIAL0_BASE + 10 * instance + k for k in (0, 2, 3)]
        udp = [JSON_BASE + 10 * instance + k for k in (0, 1)]
        if all(is_free(p, socket.SOCK_STREAM) for p in tcp) and all(is_free(p, socket.SOCK_DGRAM) for p in udp):
            found.append(instance)
    if len(found) < count:
        raise ConfigError(f"only {len(found)} free SITL instances for {count} firmware vehicles")
    return found
