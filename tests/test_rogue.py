"""Nobody but its agent drives a lockstep vehicle: a stranger's datagrams neither tick its clock
nor reach its recording, they are counted; frames of another system from the agent's address
are dropped too. A standalone vehicle listens on loopback only. A stranger on the run's bus is
refused at every edge (harness, agents, recorder) and counted, and changes nothing recorded."""

from __future__ import annotations

import json
import re
import socket
import subprocess
import sys
import threading
from collections.abc import Callable
from pathlib import Path

import pytest
import zenoh
from pymavlink.dialects.v20 import common as mavlink

from contracts import bus
from harness.recording.diff import DEFAULT_IGNORE, EXACT, diff
from harness.recording.reader import Recording
from vehicles.mavlink.link import MavlinkLink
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


def test_a_stranger_during_a_lockstep_run_changes_nothing_but_the_count(tmp_path: Path) -> None:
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


def test_an_exclusive_link_refuses_other_addresses_and_other_systems() -> None:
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


def test_a_standalone_vehicle_listens_on_loopback_unless_asked() -> None:
    assert VehicleConfig().bind == ("127.0.0.1", 14580)
    assert VehicleConfig(id=3, bind_host="0.0.0.0").bind == ("0.0.0.0", 14583)


# ----------------------------------------------------------------------------- the bus
def _bus_of(parent: int) -> str | None:
    """The Zenoh endpoint the children of ``parent`` were given (``--bus=...``), if one has started."""
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            ppid = int(stat.read_text().rsplit(")", 1)[1].split()[1])
            argv = (stat.parent / "cmdline").read_bytes().split(b"\0") if ppid == parent else []
        except (OSError, IndexError, ValueError):
            continue
        for arg in argv:
            if arg.startswith(b"--bus="):
                return arg.removeprefix(b"--bus=").decode()
    return None


class BusStranger(threading.Thread):
    """Joins a run's router once its clock ticks, then publishes what a stranger might on the
    run's keys until told to stop: unstamped garbage, a flood, replays through the run's own
    publisher class (numbered from 0 again), a forged tick and forged neighbour states, keys off
    the run's layout, stamps from the future, malformed events. ``sent`` counts them."""

    def __init__(self, harness: subprocess.Popen, run: str) -> None:
        super().__init__(daemon=True)
        self.harness, self.keys = harness, bus.Keys(run)
        self.done = threading.Event()
        self.sent = 0

    def run(self) -> None:
        endpoint = None
        while endpoint is None and not self.done.wait(0.05):
            endpoint = _bus_of(self.harness.pid)
        if endpoint is None:
            return
        with bus.open_session(endpoint) as session:
            clock = bus.Inbox(session, self.keys.clock)
            try:
                while json.loads(clock.get(30).payload)["tick"] < 20:
                    pass
            except bus.BusTimeout:
                return
            while not self.done.wait(0.005):
                self._spray(session)

    def _spray(self, session: zenoh.Session) -> None:
        k = self.keys
        state = {
            "t_ns": 0,
            "id": 0,
            "phase": "flying",
            "position": [0.0, 0.0],
            "velocity": [0.0, 0.0],
            "remaining_m": 1.0,
            "altitude_m": 3.0,
            "command": [0.0, 0.0],
            "tick_ns": 0,
        }
        for key, payload in (
            (k.agent(0, "state"), b"\x00garbage"),
            (k.vehicle(1, "truth"), b'{"position": [NaN, 0, 0]}'),
            (k.clock, b'{"t_ns": 1, "tick": 99}'),
        ):
            for _ in range(50):  # a flood, unstamped
                session.put(key, payload)
                self.sent += 1
        for key, payload in (
            (k.agent(0, "state"), json.dumps(state).encode()),  # a forged neighbour state
            (
                k.agent(1, "tick"),
                json.dumps({"t_ns": 0, "tick": 0, "target": [0.0, 0.0], "events": [], "neighbours": [state]}).encode(),
            ),
            (k.vehicle(0, "truth"), b'{"position": [1e9, 0, 0]}'),
            (k.prefix + "/agent/77/state", json.dumps(state).encode()),
            (k.prefix + "/intruder/0/orders", b'{"go": "home"}'),
        ):
            bus.Publisher(session, key).put(0, payload)  # numbered from 0: a replay on a busy key
            self.sent += 1
        session.put(k.agent(0, "event"), b"not an event", attachment=bus.STAMP.pack(0, 10**9))
        session.put(k.agent(0, "state"), json.dumps(state).encode(), attachment=bus.STAMP.pack(10**18, 10**9))
        self.sent += 2


def _run_with(out: Path, stranger_of: Callable[[subprocess.Popen[str]], BusStranger]) -> tuple[str, BusStranger]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "harness.cli", "run", str(SCENARIO), "--out", str(out), "--quiet"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    stranger = stranger_of(proc)
    stranger.start()
    try:
        stdout, stderr = proc.communicate(timeout=240)
    finally:
        proc.kill()
        stranger.done.set()
        stranger.join(10)
    assert proc.returncode == 0, stderr[-2000:]
    return stdout, stranger


BUS_REFUSED = ("metadata/summary:refused_bus_messages*", "metadata/recorder:refused*")


@pytest.mark.slow
def test_a_stranger_on_the_runs_bus_is_refused_and_counted_and_changes_nothing(tmp_path: Path) -> None:
    sprayed = tmp_path / "sprayed.mcap"
    stdout, stranger = _run_with(sprayed, lambda proc: BusStranger(proc, "pace2"))
    assert stranger.sent > 500, stranger.sent
    result = diff(SCENARIO.with_suffix(".mcap"), sprayed, EXACT, DEFAULT_IGNORE + BUS_REFUSED)
    assert result.equal, result.report()
    meta = Recording(sprayed).metadata()
    harness = json.loads(meta["summary"]["refused_bus_messages"])
    recorder = json.loads(meta["recorder"]["refused"])
    assert {"unstamped", "replayed", "not a key of the run", "from the future", "not JSON"} <= set(harness), harness
    assert {"unstamped", "replayed", "not a key of the run"} <= set(recorder), recorder
    assert sum(harness.values()) > 300 and "refused from the bus" in stdout


def test_numbers_too_big_for_a_float_are_refused_at_the_harness_edge() -> None:
    """JSON integers have no size limit; ``math.isfinite`` of one past 1e308 raised
    OverflowError, which no edge caught: one such truth or state could stop the harness. The
    parser now refuses a number past a double's range (a truth: not JSON; a state: not a state)."""
    from harness.run.intake import Intake

    intake = Intake(bus.Keys("r"), members=2)
    truth = {"position": [10**400, 0, 0], "velocity": [0, 0, 0], "on_ground": True}
    truth |= {"refused_datagrams": 0, "refused_frames": 0}
    state = {"id": 1, "t_ns": 0, "phase": "flying", "position": [0, 0], "velocity": [0, -(10**400)]}
    state |= {"remaining_m": 1.0}
    for seq, (key, msg) in enumerate((("r/vehicle/0/truth", truth), ("r/agent/1/state", state))):
        received = bus.Received(f"swarm/{key}", 0, json.dumps(msg).encode(), seq)
        assert intake.take(received, None) is None
    assert intake.refused == {"not JSON": 1, "not a state": 1}
