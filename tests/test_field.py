"""Autopilots in a swarm run: a scenario vehicle at a MAVLink URL is not started by the harness;
its agent flies it beside emulated ones, on the wall clock, and outlives the harness.

The autopilot here is the emulator, started by the test outside the harness (CI has no PX4 or
ArduPilot), with a ground station of the test's own on a second link to watch it."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from contracts.geo import Home
from harness.ground.gcs import GroundStation
from harness.run.ports import free_port, free_udp_port
from harness.run.supervise import stop_process
from tests.test_external_link import emulator
from vehicles.autopilot.personas import PERSONAS, Mode

START, TARGET = (0.0, -3.0), (6.0, -3.0)
"""The external vehicle's start and target in the scenario frame (its home is the start)."""

SCENARIO = """
name = "{name}"
duration_s = 60.0
clock = "realtime"

[environment]
size_m = [40.0, 40.0]
altitude_m = 3.0

[agents]
policy = "builtin:pace"
max_speed = 3.0
observation_range_m = 30.0
on_end = "land"

[[vehicles]]
start = [0.0, -3.0]
target = [6.0, -3.0]
mavlink = "{url}"

[[vehicles]]
start = [0.0, 3.0]
target = [6.0, 3.0]
"""


@contextmanager
def autopilot(persona: str = "px4", start: tuple[float, float] = START) -> Iterator[tuple[str, GroundStation]]:
    """An emulator at ``tcpout://`` (as SITL serves TCP), homed at ``start``, and a ground
    station on its UDP link; yields the agent's URL and the ground station."""
    tcp, gcs_port, vehicle_port = free_port(), free_udp_port(), free_udp_port()
    lat, lon, alt = Home().to_global(*start, 0.0)
    args = ("--persona", persona, "--tcp", f"127.0.0.1:{tcp}", f"--home={lat!r},{lon!r},{alt!r}")
    gcs = GroundStation(gcs_port, vehicle_port)
    try:
        with emulator(*args, "--bind", f"127.0.0.1:{vehicle_port}", "--target", f"127.0.0.1:{gcs_port}"):
            yield f"tcpout://127.0.0.1:{tcp}", gcs
    finally:
        gcs.close()


def scenario_file(tmp: Path, name: str, url: str) -> Path:
    path = tmp / f"{name}.toml"
    path.write_text(SCENARIO.format(name=name, url=url))
    return path


def mode_of(gcs: GroundStation, persona: str = "px4", timeout: float = 5.0) -> Mode | None:
    beat = gcs.wait("HEARTBEAT", timeout, lambda m: m.get_srcComponent() == 1)
    return PERSONAS[persona]().mode_from_custom_mode(beat.custom_mode)


def local_position(gcs: GroundStation) -> np.ndarray:
    m = gcs.wait("LOCAL_POSITION_NED", 5.0)
    return np.array([m.x, m.y, m.z])


def agents_of(url: str) -> list[int]:
    """Pids of agent processes flying the vehicle at ``url`` (an orphan's, once its harness died)."""
    pids = []
    for entry in Path("/proc").iterdir():
        try:
            argv = (entry / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if b"agents" in argv and f"--mavlink={url}".encode() in argv:
            pids.append(int(entry.name))
    return pids


@pytest.mark.slow  # about 30 s of flight on the wall clock; .ci/run runs it
def test_a_mixed_swarm_reaches_its_targets_and_the_autopilot_is_left_landing(tmp_path: Path) -> None:
    with autopilot() as (url, gcs):
        out = tmp_path / "mixed.mcap"
        result = subprocess.run(
            [sys.executable, "-m", "harness.cli", "run", str(scenario_file(tmp_path, "mixed2", url))]
            + ["--out", str(out), "--summary", str(out.with_suffix(".json")), "--quiet"],
            capture_output=True,
            text=True,
            timeout=180,
        )
        assert result.returncode == 0, result.stderr
        summary = json.loads(out.with_suffix(".json").read_text())
        assert summary["success"] and summary["clock"] == "realtime", summary
        deadline = time.monotonic() + 10.0
        while mode_of(gcs) is not Mode.LAND and time.monotonic() < deadline:
            pass
        assert mode_of(gcs) is Mode.LAND  # on_end: a hold, then land
    with open(out, "rb") as f:
        summary = make_reader(f).get_summary()
        assert summary is not None
        topics = {c.topic.split("/", 2)[-1] for c in summary.channels.values()}
    assert {"agent/0/state", "agent/1/state", "vehicle/1/truth"} <= topics
    assert "vehicle/0/truth" not in topics  # the harness has no truth of a real vehicle: its agent reports


@pytest.mark.slow  # about 30 s of flight on the wall clock; .ci/run runs it
def test_the_agent_of_an_autopilot_flies_on_to_its_target_when_the_harness_is_killed(tmp_path: Path) -> None:
    """SIGKILL the harness once the external vehicle is under way: its agent (a Zenoh peer, not
    a child that dies with the harness) flies it to the target; stopped, it lands it."""
    with autopilot() as (url, gcs):
        harness = subprocess.Popen(
            [sys.executable, "-m", "harness.cli", "run", str(scenario_file(tmp_path, "killed2", url))]
            + ["--out", str(tmp_path / "killed.mcap"), "--quiet"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
        )
        try:
            deadline = time.monotonic() + 90.0
            while local_position(gcs)[0] < 1.0:  # north of home: it is flying to the target
                assert time.monotonic() < deadline and harness.poll() is None, "never under way"
            harness.kill()
            harness.wait(10.0)
            (agent,) = agents_of(url)
            deadline = time.monotonic() + 30.0
            while np.hypot(*(local_position(gcs)[:2] - (np.array(TARGET) - START))) > 1.0:
                assert time.monotonic() < deadline, "the orphaned agent did not reach the target"
            os.kill(agent, signal.SIGINT)
            deadline = time.monotonic() + 10.0
            while mode_of(gcs) is not Mode.LAND:
                assert time.monotonic() < deadline, "not landing after the agent was stopped"
        finally:
            stop_process(harness)
            for pid in agents_of(url):
                os.kill(pid, signal.SIGKILL)


@pytest.mark.parametrize("field", ["mavlink", "start"])
def test_swarm_check_names_the_field_of_a_bad_external_vehicle(tmp_path: Path, field: str) -> None:
    text = SCENARIO.format(name="bad", url="udp://nowhere")
    if field == "start":
        text = SCENARIO.format(name="bad", url="tcpout://127.0.0.1:5760").replace(
            "start = [0.0, -3.0]", "start = [0.0, -300.0]"
        )
    path = tmp_path / "bad.toml"
    path.write_text(text)
    result = subprocess.run(
        [sys.executable, "-m", "harness.cli", "check", str(path)], capture_output=True, text=True, timeout=60
    )
    assert result.returncode == 2 and f"vehicles[0].{field}" in result.stderr, result.stderr


FIELD = SCENARIO.format(name="field2", url="tcpout://127.0.0.1:1") + 'mavlink = "tcpout://127.0.0.1:2"\n'
"""Both vehicles autopilots (the URLs are given on each agent's command line, as in the field)."""


@contextmanager
def standalone_agent(scenario: Path, index: int, url: str, listen: str, peer: str) -> Iterator[subprocess.Popen]:
    """``python -m agents --scenario`` as docs/field.md runs it on a companion computer."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "agents", "--scenario", str(scenario), "--id", str(index), f"--mavlink={url}"]
        + [f"--listen={listen}", f"--bus={peer}", "--run=field2"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        yield proc
    finally:
        stop_process(proc)


@pytest.mark.slow  # about 30 s of flight on the wall clock; .ci/run runs it
def test_standalone_agents_hear_each_other_and_fly_without_any_harness(tmp_path: Path) -> None:
    """The field setup: two companions, each `python -m agents --scenario`, each a Zenoh peer of
    the other; no harness, no router. Both reach their targets having heard each other."""
    from contracts import bus

    scenario = tmp_path / "field2.toml"
    scenario.write_text(FIELD)
    a, b = (f"tcp/127.0.0.1:{free_port()}" for _ in range(2))
    with autopilot() as (url0, gcs0), autopilot(start=(0.0, 3.0)) as (url1, gcs1):
        with standalone_agent(scenario, 0, url0, a, b), standalone_agent(scenario, 1, url1, b, a):
            with bus.open_session(a, listen="tcp/127.0.0.1:0") as session:  # as a ground laptop joins
                states = bus.Inbox(session, bus.Keys("field2").agent("*", "state"))
                heard: dict[int, set[int]] = {0: set(), 1: set()}
                arrived: set[int] = set()
                deadline = time.monotonic() + 90.0
                while arrived != {0, 1}:
                    assert time.monotonic() < deadline, (arrived, heard)
                    try:
                        s = json.loads(states.get(1.0).payload)
                    except bus.BusTimeout:
                        continue
                    heard[s["id"]] |= {j for j, _ in s.get("heard", [])}
                    if s["phase"] == "flying" and s["remaining_m"] < 1.0:
                        arrived.add(s["id"])
                assert heard == {0: {1}, 1: {0}}
        for gcs in (gcs0, gcs1):  # stopped: each left its vehicle landing
            deadline = time.monotonic() + 10.0
            while mode_of(gcs) is not Mode.LAND:
                assert time.monotonic() < deadline


@pytest.mark.slow  # about 20 s of flight on the wall clock; .ci/run runs it
def test_an_agent_whose_loop_fails_in_flight_still_leaves_its_vehicle_landing() -> None:
    """A bug in the decision (here: the policy raises once flying) ends the agent's loop; on the
    way out it puts its autopilot in a hold, then lands it, and the error still propagates."""
    from agents.companion.config import AgentConfig
    from agents.companion.process import AgentHost
    from contracts import bus
    from contracts.mavlink_url import parse_url

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with bus.open_session(endpoint, router=True), autopilot() as (url, gcs):
        config = AgentConfig(bus=endpoint, run="failing", realtime=True, mavlink=parse_url(url), altitude_m=3.0)
        host = AgentHost([config])
        (agent,) = host.agents.values()

        class Broken:
            def act(self, obs: object) -> np.ndarray:
                raise RuntimeError("a bug in the policy")

        agent.policy = Broken()
        with pytest.raises(RuntimeError, match="a bug in the policy"):
            host.run()
        assert agent.companion.phase.value == "ended"
        deadline = time.monotonic() + 10.0
        while mode_of(gcs) is not Mode.LAND:
            assert time.monotonic() < deadline, "not landing after the agent failed"
