"""PX4 SITL that a run starts itself: on its own SIH physics (wall clock), or on the identified
model through PX4's simulator interface (lockstep).

A scenario vehicle with ``firmware = "px4-sitl"`` is PX4's ``bin/px4 -i I -d etc`` from a build
folder of ``px4_sitl_default``, in a working folder of its own (its parameters and logs), homed
at the vehicle's start:

- ``physics = "sih"`` (the default): one process, on the SIH quad (airframe ``10040``,
  ``sihsim_quadx``). SIH is PX4's own physics, inside the process, on the wall clock; it has no
  wind and no payload.
- ``physics = "model"``: two processes. The physics, ``python -m vehicles --backend px4-hil
  --instance I`` (the identified model, with the scenario's wind, noise and payload), listens on
  TCP 4560 + I; then PX4 on the Iris airframe for an external simulator (``10016``,
  ``none_iris``) connects to it and runs in lockstep with it.

Its agent flies it over PX4's offboard MAVLink link (``mavlink start -m onboard``, local UDP
14580 + I, remote 14540 + I), which PX4 opens towards 127.0.0.1: the agent listens at
``udpin://127.0.0.1:14540+I``. The system id is PX4's own (``MAV_SYS_ID`` = I + 1).

Each vehicle gets its own instance number I, whose UDP ports (PX4's ``px4-rc.mavlink``) are free
when the run is planned. Beyond instance 9 PX4 sends every offboard link to 14549, so a run has
at most 10 PX4 SITL vehicles.
"""

from __future__ import annotations

import itertools
import socket
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

from agents.scenario.model import MODEL, SIH  # noqa: F401  (what a Px4Sitl flies)
from contracts.errors import ConfigError
from contracts.mavlink_url import MavlinkUrl, parse_url
from harness.run.ports import is_free
from harness.run.supervise import ProcessSpec

KIND = "px4-sitl"
OFFBOARD_LOCAL, OFFBOARD_REMOTE = 14580, 14540
"""PX4 instance I's offboard (API) link: it listens on 14580 + I and sends to 14540 + I."""
PORT_BASES = (14580, 14540, 14280, 14030, 13030, 13280, 18570, 19450, 19410)
"""Every UDP port base of ``px4-rc.mavlink`` (offboard, payload, gimbal, ground station, SIH
display links, local and remote): instance I uses base + I of each."""
SIMULATOR_BASE = 4560
"""PX4 instance I's ``simulator_mavlink`` connects to TCP 4560 + I (``px4-rc.mavlinksim``)."""
MAX_INSTANCES = 10
AIRFRAMES = {SIH: ("10040", "sihsim_quadx"), MODEL: ("10016", "none_iris")}
"""PX4's airframe (``SYS_AUTOSTART``, ``PX4_SIM_MODEL``) for each physics: the SIH quadrotor, and
the Iris for a simulator over MAVLink (its ``CA_ROTOR*`` are ``vehicles.firmware_physics.mixer.PX4_IRIS``)."""
HIL_PHYSICS = (sys.executable, "-m", "vehicles", "--backend", "px4-hil")
HIL_UP = "physics on tcp"
"""What the physics process logs once it listens (``vehicles.firmware_physics.px4_hil.main``)."""


@dataclass(frozen=True)
class Px4Sitl:
    """One scenario vehicle that the run starts as PX4 SITL on SIH."""

    index: int
    instance: int
    """PX4's ``-i``: its ports and its system id (``instance + 1``)."""
    build: Path
    """The ``px4_sitl_default`` build folder: ``bin/px4`` and ``etc``."""
    physics: str = SIH
    """``sih`` or ``model`` (``agents.scenario.model.PHYSICS``)."""

    kind: ClassVar[str] = KIND

    @property
    def url(self) -> MavlinkUrl:
        return parse_url(f"udpin://127.0.0.1:{OFFBOARD_REMOTE + self.instance}")

    @property
    def up_line(self) -> str:
        """What PX4 logs once its offboard link is open."""
        return f"on udp port {OFFBOARD_LOCAL + self.instance} remote port {OFFBOARD_REMOTE + self.instance}"

    def hil_physics(self, home: tuple[float, float, float], options: list[str], log: Path) -> ProcessSpec:
        """The physics process of ``physics = "model"``, homed at ``home``: ``options`` are the
        scenario's wind, noise, payload and seed for it and its place in the run."""
        lat, lon, alt = home
        argv = (*HIL_PHYSICS, f"--instance={self.instance}", f"--home={lat!r},{lon!r},{alt!r}", *options)
        return ProcessSpec(f"physics/{self.index}", argv, log)

    def process(self, home: tuple[float, float, float], workdir: Path) -> ProcessSpec:
        """PX4 homed at ``home`` (lat, lon, alt), its parameters and logs in ``workdir``, its output
        in ``workdir.log``."""
        lat, lon, alt = home
        airframe, model = AIRFRAMES[self.physics]
        simulator = (("PX4_SIMULATOR", "sihsim"),) if self.physics == SIH else ()
        env = (
            ("PX4_SYS_AUTOSTART", airframe),
            *simulator,
            ("PX4_SIM_MODEL", model),
            ("PX4_HOME_LAT", repr(lat)),
            ("PX4_HOME_LON", repr(lon)),
            ("PX4_HOME_ALT", repr(alt)),
        )
        argv = (str(self.build / "bin" / "px4"), "-i", str(self.instance), "-d", str(self.build / "etc"))
        return ProcessSpec(f"firmware/{self.index}", argv, workdir.with_suffix(".log"), cwd=workdir, env=env)


def checked_build(build: Path, index: int) -> Path:
    """``build`` if it is a PX4 SITL build folder; ``ConfigError`` saying what is missing."""
    for needed in (build / "bin" / "px4", build / "etc" / "init.d-posix" / "rcS"):
        if not needed.is_file():
            raise ConfigError(f"vehicles[{index}]: {build} is no px4_sitl_default build folder (no {needed})")
    return build


def free_instances(count: int) -> list[int]:
    """``count`` PX4 instance numbers whose UDP ports (and simulator TCP port) are free now."""
    free = (
        i
        for i in range(MAX_INSTANCES)
        if all(is_free(base + i, socket.SOCK_DGRAM) for base in PORT_BASES)
        and is_free(SIMULATOR_BASE + i, socket.SOCK_STREAM)
    )
    found = list(itertools.islice(free, count))
    if len(found) < count:
        raise ConfigError(f"only {len(found)} free PX4 SITL instances for {count} px4-sitl vehicles")
    return found
