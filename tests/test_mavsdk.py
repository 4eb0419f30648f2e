"""Real clients: MAVSDK 4.x flies vehicle processes as it flies PX4 SITL.

Every wait is on MAVSDK's own telemetry callbacks (a condition variable), never a sleep; the
only fixed duration is the 5 s of flight the scenario itself asks for.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Any

import pytest
from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.action import Action
from mavsdk.plugins.mission import Mission, MissionItem, MissionPlan
from mavsdk.plugins.offboard import Offboard, VelocityNedYaw
from mavsdk.plugins.telemetry import FlightMode, LandedState, Telemetry

from contracts.geo import Home
from harness.ground.gcs import free_udp_port, stop_process


class Stream:
    """Latest value of one telemetry subscription, and everything it has shown."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self.value: Any = None
        self.history: list[Any] = []

    def __call__(self, value: Any, _user_data: Any = None) -> None:
        with self._cond:
            self.value = value
            if not self.history or self.history[-1] != value:
                self.history.append(value)
            self._cond.notify_all()

    def wait_until(self, predicate: Callable[[Any], bool], timeout: float) -> Any:
        with self._cond:
            ok = self._cond.wait_for(lambda: self.value is not None and predicate(self.value), timeout)
        assert ok, f"condition not met within {timeout} s; last value {self.value!r}"
        return self.value

    def wait_for(self, seconds: float) -> None:
        """Let ``seconds`` of wall time pass while updates arrive (the scenario's flight time)."""
        deadline = time.monotonic() + seconds
        with self._cond:
            while (left := deadline - time.monotonic()) > 0:
                self._cond.wait(left)


@contextmanager
def vehicles(count: int, target_port: int) -> Iterator[list[subprocess.Popen]]:
    """``count`` vehicle processes (ids 0..count-1) sending to one MAVSDK port."""
    procs = []
    try:
        for i in range(count):
            cmd = [
                sys.executable,
                "-m",
                "vehicles",
                "--id",
                str(i),
                "--bind",
                f"127.0.0.1:{free_udp_port()}",
                "--target",
                f"127.0.0.1:{target_port}",
            ]
            procs.append(
                subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
            )
        yield procs
    finally:
        for p in procs:
            stop_process(p)


@contextmanager
def mavsdk_on(port: int, host: str = "127.0.0.1") -> Iterator[Mavsdk]:
    """A ground-station MAVSDK listening on ``udpin://host:port``, destroyed after."""
    m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        m.add_any_connection(f"udpin://{host}:{port}")
        yield m
    finally:
        m.destroy()


MISSION = ((0.0, 10.0), (10.0, 10.0))
"""The mission's waypoints, metres north and east of home, at ``MISSION_ALT_M``."""
MISSION_ALT_M = 5.0


def fly_the_first_flight(system: Any) -> None:
    """What a MAVSDK user flies first: arm, take off, 5 s at 2 m/s north in offboard, a mission
    of two waypoints uploaded, downloaded and flown to its end, land. Both the PX4 persona (here)
    and PX4 SITL itself (tests/test_px4_sitl.py) must pass it unchanged."""
    tel, action, offboard, mission = Telemetry(system), Action(system), Offboard(system), Mission(system)
    health, armed, in_air = Stream(), Stream(), Stream()
    landed, mode, pv, home, progress = Stream(), Stream(), Stream(), Stream(), Stream()
    tel.subscribe_health_all_ok(health)
    tel.subscribe_armed(armed)
    tel.subscribe_in_air(in_air)
    tel.subscribe_landed_state(landed)
    tel.subscribe_flight_mode(mode)
    tel.subscribe_position_velocity_ned(pv)
    tel.subscribe_home(home)
    mission.subscribe_mission_progress(progress)

    health.wait_until(bool, 60)  # PX4's estimator settles in seconds after boot
    action.arm()
    armed.wait_until(bool, 5)
    action.takeoff()
    in_air.wait_until(bool, 10)
    landed.wait_until(lambda s: s == LandedState.IN_AIR, 15)
    mode.wait_until(lambda m: m == FlightMode.HOLD, 15)
    assert FlightMode.TAKEOFF in mode.history
    # PX4 ends TAKEOFF short of the height (at about 2 m of 2.5) and climbs the rest in HOLD
    settled = pv.wait_until(lambda v: abs(v.velocity.down_m_s) < 0.05, 15)
    assert -settled.position.down_m == pytest.approx(2.5, abs=0.3)

    start = pv.value.position
    offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
    offboard.start()
    mode.wait_until(lambda m: m == FlightMode.OFFBOARD, 5)
    offboard.set_velocity_ned(VelocityNedYaw(2.0, 0.0, 0.0, 0.0))
    leg = len(pv.history)
    pv.wait_for(5.0)
    top = max(v.velocity.north_m_s for v in pv.history[leg:])
    offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
    stopped = pv.wait_until(lambda v: abs(v.velocity.north_m_s) < 0.05, 10)
    north = stopped.position.north_m - start.north_m
    # towards 2 m/s north, and about 10 m with the rise and the stop. The airframes differ: the
    # identified model reaches 2 m/s and flies 10 m; PX4 on SIH's quad was at 1.6 m/s after the
    # 5 s and flew 8.4 m (docs/results.md compares the velocity steps)
    assert 1.4 < top < 2.3
    assert 7.0 < north < 11.5
    assert abs(stopped.position.east_m - start.east_m) < 1.0  # SIH: 0.56 m (its estimator settling), the model: 0.0
    offboard.stop()
    mode.wait_until(lambda m: m == FlightMode.HOLD, 5)

    origin = Home(home.value.latitude_deg, home.value.longitude_deg, home.value.absolute_altitude_m)
    items = [_waypoint(*origin.to_global(n, e, 0.0)[:2]) for n, e in MISSION]
    mission.upload_mission(MissionPlan(items))
    downloaded = mission.download_mission().mission_items
    assert [(round(i.latitude_deg, 7), round(i.longitude_deg, 7)) for i in downloaded] == [
        (round(i.latitude_deg, 7), round(i.longitude_deg, 7)) for i in items
    ]
    progress.wait_until(lambda p: p.total == len(MISSION), 10)  # the autopilot has taken it in (MISSION_CURRENT)
    mission.start_mission()
    mode.wait_until(lambda m: m == FlightMode.MISSION, 5)
    progress.wait_until(lambda p: p.current == p.total == len(MISSION), 60)
    last = pv.wait_until(lambda v: abs(v.velocity.north_m_s) + abs(v.velocity.east_m_s) < 0.2, 30).position
    assert (last.north_m, last.east_m) == (
        pytest.approx(MISSION[-1][0], abs=1.5),
        pytest.approx(MISSION[-1][1], abs=1.5),
    )
    assert -last.down_m == pytest.approx(MISSION_ALT_M, abs=0.5)

    action.land()
    mode.wait_until(lambda m: m == FlightMode.LAND, 5)
    landed.wait_until(lambda s: s == LandedState.ON_GROUND, 40)
    armed.wait_until(lambda a: not a, 15)
    assert not in_air.wait_until(lambda a: not a, 5)


def _waypoint(lat: float, lon: float) -> MissionItem:
    return MissionItem(
        latitude_deg=lat,
        longitude_deg=lon,
        relative_altitude_m=MISSION_ALT_M,
        speed_m_s=3.0,
        is_fly_through=False,
        acceptance_radius_m=1.0,
    )


@pytest.mark.slow  # > 15 s; .ci/run runs it, plain pytest does not
def test_mavsdk_flies_a_vehicle() -> None:
    port = free_udp_port()
    with ExitStack() as stack:
        stack.enter_context(vehicles(1, port))
        drone = stack.enter_context(mavsdk_on(port))
        system = drone.first_autopilot(20.0)
        assert system is not None, "MAVSDK did not discover the vehicle"
        fly_the_first_flight(system)


def test_one_mavsdk_finds_five_vehicles() -> None:
    port = free_udp_port()
    with vehicles(5, port), mavsdk_on(port) as drone:
        discoveries = Stream()
        counter = iter(range(1, 1000))
        drone.subscribe_on_new_system(lambda _ud: discoveries(next(counter)))  # no MAVSDK calls in callbacks
        discoveries(0)
        discoveries.wait_until(lambda _: len(drone.get_systems()) >= 5, 20)
        ids = sorted(s.get_system_id() for s in drone.get_systems())
        assert ids == [1, 2, 3, 4, 5]


def test_default_ports_are_found_like_px4_sitl_instance_n() -> None:
    """No --bind, no --target: vehicle N sends to 14540+N, where MAVSDK's udpin listens.
    (N = 137 keeps the ports clear of a real PX4 SITL on this machine.)"""
    n = 137
    proc = subprocess.Popen(
        [sys.executable, "-m", "vehicles", "--id", str(n)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        with mavsdk_on(14540 + n, host="0.0.0.0") as drone:
            system = drone.first_autopilot(20.0)
            assert system is not None and system.get_system_id() == n + 1
    finally:
        stop_process(proc)


@pytest.mark.slow  # > 15 s; .ci/run runs it, plain pytest does not
def test_mavsdk_watches_a_vehicle_of_a_real_time_swarm_run(tmp_path: Path) -> None:
    """--realtime is what outside clients need: MAVSDK joins a vehicle of a running swarm (the
    vehicle answers every peer) and sees its agent fly it in OFFBOARD."""
    out = tmp_path / "rt.mcap"
    run = subprocess.Popen(
        [sys.executable, "-m", "harness.cli", "run", "training", "--realtime", "--out", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    assert run.stderr is not None
    try:
        for line in run.stderr:  # the first progress line: everyone is up
            if line.startswith("  t="):
                break
        log = (tmp_path / "rt.logs" / "vehicle_0.log").read_text()
        found = re.search(r"udp 127\.0\.0\.1:(\d+)", log)
        assert found is not None, log
        port = int(found.group(1))
        m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        try:
            m.add_any_connection(f"udpout://127.0.0.1:{port}")
            system = m.first_autopilot(20.0)
            assert system is not None and system.get_system_id() == 1
            tel = Telemetry(system)
            mode, pv = Stream(), Stream()
            tel.subscribe_flight_mode(mode)
            tel.subscribe_position_velocity_ned(pv)
            mode.wait_until(lambda x: x == FlightMode.OFFBOARD, 30)
            pv.wait_until(lambda v: v.velocity.north_m_s > 0.5, 30)  # towards its target, 80 m north
        finally:
            m.destroy()
        os.killpg(run.pid, signal.SIGINT)
        run.communicate(timeout=60)
        assert run.returncode == 130
    finally:
        stop_process(run)
