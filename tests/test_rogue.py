"""Nobody but its agent drives a lockstep vehicle: a stranger's datagrams neither tick its clock
nor reach its recording, they are counted; frames of another system from the agent's address
are dropped too. A standalone vehicle listens on loopback only."""

from __future__ import annotations

import re
import socket
import subprocess
import sys
import threading
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from harness.diff import DEFAULT_IGNORE, EXACT, diff
from harness.mcap_reader import Recording
from vehicles.link import MavlinkLink
from vehicles.vehicle import VehicleConfig

SCENARIO = Path(__file__).resolve().parent.parent / "recordings" / "pace2.toml"
REFUSED = ("vehicle/*/truth:refused_*", "metadata/summary:refused_*", "metadata/summary:vehicles*refused_*")


def _frames() -> list[bytes]:
    """What a stranger might send: a heartbeat, an arm command, a setpoint, garbage, an empty datagram."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    return [
        mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mav),
        mav.command_long_encode(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(mav),
        mav.set_position_target_local_ned_encode(0, 1, 1, 1, 0b110111000111, 0, 0, 0, 5, 5, 0, 0, 0, 0, 0, 0).pack(mav),
        b"\xfd\x09garbage",
        b"",
    ]


class Stranger(threading.Thread):
    """Waits for the run's vehicle logs to name their ports, then sprays datagrams at them until
    told to stop; ``sent`` counts them."""

    def __init__(self, logs: Path, vehicles: int) -> None:
        super().__init__(daemon=True)
        self.logs, self.vehicles = logs, vehicles
        self.done = threading.Event()
        self.sent: dict[int, int] = {}

    def ports(self) -> dict[int, int]:
        found = {}
        for i in range(self.vehicles):
            log = self.logs / f"vehicle_{i}.log"
            match = re.search(r"udp 127\.0\.0\.1:(\d+) ->", log.read_text()) if log.exists() else None
            if match:
                found[i] = int(match.group(1))
        return found

    def run(self) -> None:
        ports: dict[int, int] = {}
        while len(ports) < self.vehicles and not self.done.wait(0.05):
            ports = self.ports()
        frames = _frames()
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            while not self.done.wait(0.01):
                for i, port in ports.items():
                    for f in frames:
                        try:
                            sock.sendto(f, ("127.0.0.1", port))
                            self.sent[i] = self.sent.get(i, 0) + 1
                        except OSError:
                            pass  # the vehicle has stopped


def _run(out: Path, stranger: Stranger | None = None) -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "harness.cli", "run", str(SCENARIO), "--out", str(out), "--quiet"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    if stranger is not None:
        stranger.start()
    try:
        stdout, stderr = proc.communicate(timeout=240)
    finally:
        proc.kill()
        if stranger is not None:
            stranger.done.set()
            stranger.join(5)
    assert proc.returncode == 0, stderr[-2000:]


def test_a_stranger_during_a_lockstep_run_changes_nothing_but_the_count(tmp_path):
    clean, sprayed = tmp_path / "clean.mcap", tmp_path / "sprayed.mcap"
    _run(clean)
    stranger = Stranger(sprayed.with_suffix(".logs"), 2)
    _run(sprayed, stranger)
    assert sum(stranger.sent.values()) > 100, stranger.sent
    result = diff(clean, sprayed, EXACT, DEFAULT_IGNORE + REFUSED)
    assert result.equal, result.report()
    summary = Recording(sprayed).metadata()["summary"]
    refused = int(summary["refused_datagrams"])
    assert 0 < refused <= sum(stranger.sent.values())
    assert int(Recording(clean).metadata()["summary"]["refused_datagrams"]) == 0


def test_an_exclusive_link_refuses_other_addresses_and_other_systems():
    with MavlinkLink(2, 1, ("127.0.0.1", 0), ("127.0.0.1", 0)) as agent_end:
        agent = agent_end.address
        with (
            MavlinkLink(2, 1, ("127.0.0.1", 0), agent, exclusive_system=2) as vehicle,
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as stranger,
        ):
            got: list[mavlink.MAVLink_message] = []
            stranger.sendto(_frames()[0], vehicle.address)
            assert not vehicle.receive_one(got.append, 5.0)
            assert vehicle.stats.refused_datagrams == 1 and got == []
            own = mavlink.MAVLink(None, srcSystem=2, srcComponent=191)
            other = mavlink.MAVLink(None, srcSystem=9, srcComponent=191)
            data = own.heartbeat_encode(18, 8, 0, 0, 4).pack(own) + other.heartbeat_encode(18, 8, 0, 0, 4).pack(other)
            agent_end.socket.sendto(data, vehicle.address)
            assert vehicle.receive_one(got.append, 5.0)
            assert [m.get_srcSystem() for m in got] == [2] and vehicle.stats.refused_frames == 1
            vehicle.send(own.heartbeat_encode(18, 8, 0, 0, 4))
            vehicle.flush()
            assert vehicle.stats.datagrams_out == 1  # to the agent only: the stranger is no peer


def test_a_standalone_vehicle_listens_on_loopback_unless_asked():
    assert VehicleConfig().bind == ("127.0.0.1", 14580)
    assert VehicleConfig(id=3, bind_host="0.0.0.0").bind == ("0.0.0.0", 14583)
