"""An agent flies a vehicle it did not start, at a MAVLink URL, as it would fly PX4 or ArduPilot:
over ``udpin://``, ``udpout://``, ``tcpout://`` (the emulator serving TCP, as SITL serves 5760)
and ``serial://`` (two pseudo-terminals joined by a null modem), in both personas. The vehicle
is an emulator started by the test, outside any harness, and the agent's system id is not the
vehicle's: it learns the vehicle's from the first autopilot heartbeat."""

from __future__ import annotations

import os
import select
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from agents.companion.agent import Agent
from agents.companion.autopilot_link import COMPONENT_ID, Phase
from agents.companion.config import AgentConfig
from agents.policies import PACE
from contracts.mavlink_url import parse_url
from harness.run.ports import free_port, free_udp_port
from harness.run.supervise import stop_process
from vehicles.autopilot.personas import Mode
from vehicles.mavlink.endpoints import open_endpoint

TARGET_NE = (8.0, -3.0)
"""Where the agent is sent, m north and east of the vehicle's home (the scenario's origin)."""


@contextmanager
def emulator(*args: str) -> Iterator[subprocess.Popen]:
    """A vehicle process, up once it has printed its banner (its links are open by then). Its
    UDP ports are free ones unless ``args`` name them: the defaults (14580 + id, 14540 + id) are
    PX4 SITL's too."""
    own = tuple(
        word for flag in ("--bind", "--target") if flag not in args for word in (flag, f"127.0.0.1:{free_udp_port()}")
    )
    proc = subprocess.Popen(
        [sys.executable, "-m", "vehicles", *args, *own],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        assert proc.stderr is not None
        ready, _, _ = select.select([proc.stderr], [], [], 30.0)
        assert ready and "persona, system id" in proc.stderr.readline(), "the vehicle did not come up"
        yield proc
    finally:
        stop_process(proc)


@contextmanager
def null_modem() -> Iterator[tuple[str, str]]:
    """Two pseudo-terminals whose masters a thread joins byte for byte: a wire between the
    device paths it yields."""
    (a_master, a_slave), (b_master, b_slave) = os.openpty(), os.openpty()
    stop = threading.Event()

    def pump() -> None:
        while not stop.is_set():
            ready, _, _ = select.select([a_master, b_master], [], [], 0.1)
            for fd in ready:
                try:
                    data = os.read(fd, 4096)
                except OSError:
                    return
                os.write(b_master if fd == a_master else a_master, data)

    thread = threading.Thread(target=pump, daemon=True)
    thread.start()
    try:
        yield os.ttyname(a_slave), os.ttyname(b_slave)
    finally:
        stop.set()
        thread.join(timeout=5.0)
        for fd in (a_master, a_slave, b_master, b_slave):
            os.close(fd)


class Pilot:
    """An agent on the link at ``url``, stepped by hand as its process steps it on the wall clock."""

    def __init__(self, text: str, **config: Any) -> None:
        url = parse_url(text)
        self.config = AgentConfig(
            id=6, bus="unused", realtime=True, mavlink=url, policy=PACE, max_speed=5.0, altitude_m=3.0, **config
        )
        self.link = open_endpoint(url, self.config.system_id, COMPONENT_ID)
        self.agent = Agent(self.config, self.link)
        self.sent: list[str] = []
        send = self.link.send

        def counted(msg: mavlink.MAVLink_message) -> None:
            self.sent.append(msg.get_type())
            send(msg)

        self.link.send = counted  # type: ignore[method-assign]
        self.tick = {"t_ns": 0, "target": list(TARGET_NE), "events": [], "neighbours": []}

    def step(self) -> None:
        companion = self.agent.companion
        before = companion.state.time_ns
        self.link.receive_one(companion.ingest, 0.1)
        now = time.monotonic_ns()
        if companion.state.time_ns not in (before, -1):
            self.agent.decide(now, self.tick)
        else:
            self.agent.service(now)
        self.link.flush()

    def until(self, done: Callable[[], bool], what: str, timeout_s: float = 60.0) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.step()
            if done():
                return
        c = self.agent.companion
        raise AssertionError(
            f"{what}: not within {timeout_s} s (phase {c.phase}, failure {c.failure!r}, position {c.position_ne()})"
        )

    def at_target(self) -> bool:
        position = self.agent.companion.position_ne()
        return self.agent.companion.flying and position is not None and np.hypot(*(position - TARGET_NE)) < 1.0

    def close(self) -> None:
        self.link.close()


def fly(url: str) -> Agent:
    """The agent at ``url`` flies its vehicle to ``TARGET_NE``; returns it there (or fails)."""
    pilot = Pilot(url)
    try:
        pilot.until(pilot.at_target, "at the target")
        return pilot.agent
    finally:
        pilot.close()


@pytest.mark.parametrize("persona", ["px4", pytest.param("ardupilot", marks=pytest.mark.slow)])
def test_an_agent_flies_a_vehicle_over_tcp(persona: str) -> None:
    port = free_port()
    with emulator("--persona", persona, "--id", "2", "--tcp", f"127.0.0.1:{port}"):
        agent = fly(f"tcpout://127.0.0.1:{port}")
    assert agent.companion.target_system == 3 and agent.link.mav.srcSystem == 7  # learnt, not assumed


@pytest.mark.slow
@pytest.mark.parametrize("persona", ["px4", "ardupilot"])
def test_an_agent_flies_a_vehicle_that_sends_to_it_over_udp(persona: str) -> None:
    port = free_udp_port()
    with emulator("--persona", persona, "--bind", f"127.0.0.1:{free_udp_port()}", "--target", f"127.0.0.1:{port}"):
        fly(f"udpin://127.0.0.1:{port}")


def test_an_agent_flies_a_vehicle_it_must_talk_to_first_over_udp() -> None:
    """``udpout://``: the vehicle sends to a port nobody listens on, and answers the agent only
    once the agent has talked (its heartbeat)."""
    port = free_udp_port()
    with emulator("--bind", f"127.0.0.1:{port}", "--target", f"127.0.0.1:{free_udp_port()}"):
        fly(f"udpout://127.0.0.1:{port}")


@pytest.mark.parametrize("persona", ["px4", pytest.param("ardupilot", marks=pytest.mark.slow)])
def test_an_agent_flies_a_vehicle_over_a_serial_line(persona: str) -> None:
    with null_modem() as (vehicle_end, agent_end):
        with emulator(
            "--persona", persona, "--serial", f"{vehicle_end}:115200", "--target", f"127.0.0.1:{free_udp_port()}"
        ):
            fly(f"serial://{agent_end}:115200")


@pytest.mark.parametrize("scheme", ["tcpout", "udpin"])
def test_the_agent_process_flies_an_autopilot_at_a_url(scheme: str) -> None:
    """``python -m agents --realtime --mavlink URL`` (the field setup's process, and the agent of
    firmware a run starts: ArduCopter at ``tcpout://``, PX4 at ``udpin://``): its target comes in
    tick messages on the bus, its states say where it is, and with ``--record-link`` the raw
    link goes on the bus both ways, named as the vehicle sees them."""
    import json

    from contracts import bus

    port, endpoint = free_port() if scheme == "tcpout" else free_udp_port(), f"tcp/127.0.0.1:{free_port()}"
    keys = bus.Keys("field")
    vehicle: tuple[str, ...] = ("--tcp", f"127.0.0.1:{port}")
    if scheme == "udpin":  # the vehicle sends to the agent's port, as PX4 sends to 14540 + N
        vehicle = ("--bind", f"127.0.0.1:{free_udp_port()}", "--target", f"127.0.0.1:{port}")
    with bus.open_session(endpoint, router=True) as session, emulator(*vehicle):
        states = bus.Inbox(session, keys.agent(0, "state"))
        raw = bus.Inbox(session, keys.vehicle(0, "mavlink/*"))
        ticks = bus.Publisher(session, keys.agent(0, "tick"))
        agent = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "agents",
                "--id",
                "0",
                "--bus",
                endpoint,
                "--run",
                "field",
                "--realtime",
                f"--mavlink={scheme}://127.0.0.1:{port}",
                "--record-link",
                f"--policy={PACE}",
                "--max-speed=5",
                "--altitude=3",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            start_new_session=True,
        )
        try:
            deadline = time.monotonic() + 60.0
            remaining = None
            while time.monotonic() < deadline and (remaining is None or remaining > 1.0):
                ticks.put(
                    0,
                    json.dumps(
                        {"t_ns": 0, "tick": 0, "target": list(TARGET_NE), "events": [], "neighbours": []}
                    ).encode(),
                )
                try:
                    state = json.loads(states.get(1.0).payload)
                except bus.BusTimeout:
                    continue
                if state["phase"] == "flying":
                    remaining = state["remaining_m"]
            assert remaining is not None and remaining <= 1.0, remaining
            senders: dict[str, set[int]] = {"in": set(), "out": set()}
            parser = mavlink.MAVLink(None)
            for r in raw.drain():
                for msg in parser.parse_buffer(r.payload) or []:
                    senders[r.key.rsplit("/", 1)[1]].add(msg.get_srcComponent())
            # "out": what the vehicle sent (its autopilot's frames), "in": what it got (the agent's)
            assert senders == {"out": {mavlink.MAV_COMP_ID_AUTOPILOT1}, "in": {COMPONENT_ID}}
        finally:
            stop_process(agent)


@pytest.mark.parametrize("persona", ["px4", pytest.param("ardupilot", marks=pytest.mark.slow)])
def test_an_agent_yields_when_a_pilot_changes_the_mode(persona: str) -> None:
    """A ground station switches the vehicle to HOLD (PX4 AUTO.LOITER, ArduPilot LOITER) in
    flight: the agent stops sending setpoints and commands, and the vehicle stays in the pilot's mode."""
    from harness.ground.gcs import GroundStation, M

    takeover = (
        (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 3) if persona == "px4" else (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 5)
    )
    tcp, gcs_port, vehicle_port = free_port(), free_udp_port(), free_udp_port()
    gcs = GroundStation(gcs_port, vehicle_port)
    pilot: Pilot | None = None
    args = (
        "--persona",
        persona,
        "--tcp",
        f"127.0.0.1:{tcp}",
        "--bind",
        f"127.0.0.1:{vehicle_port}",
        "--target",
        f"127.0.0.1:{gcs_port}",
    )
    try:
        with emulator(*args):
            pilot = Pilot(f"tcpout://127.0.0.1:{tcp}")
            companion = pilot.agent.companion
            pilot.until(lambda: companion.flying and companion.state.mode is Mode.OFFBOARD, "flying in OFFBOARD")
            assert gcs.command(M.MAV_CMD_DO_SET_MODE, *takeover, attempts=3) == M.MAV_RESULT_ACCEPTED
            pilot.until(lambda: companion.phase is Phase.YIELDED, "yielded", timeout_s=5.0)
            pilot.sent.clear()
            for _ in range(20):  # two more seconds of the agent's loop
                pilot.step()
            assert "SET_POSITION_TARGET_LOCAL_NED" not in pilot.sent and "COMMAND_LONG" not in pilot.sent
            assert companion.yielded_to == "HOLD" and companion.state.mode is Mode.HOLD
    finally:
        if pilot is not None:
            pilot.close()
        gcs.close()


def test_a_setpoint_that_would_leave_the_geofence_is_refused() -> None:
    """The target lies beyond the fence (3 m north of home): the agent flies up to the fence and
    no further, and records the geofence event once."""
    port = free_port()
    with emulator("--tcp", f"127.0.0.1:{port}"):
        pilot = Pilot(f"tcpout://127.0.0.1:{port}", fence_m=(3.0, 20.0))
        try:
            companion = pilot.agent.companion
            pilot.until(lambda: companion.flying, "flying")
            events: list[dict] = []
            farthest = 0.0
            for _ in range(100):  # ten seconds: at 5 m/s the target would be reached in two
                pilot.step()
                events += pilot.agent.take_events()
                position = companion.position_ne()
                farthest = max(farthest, float(position[0])) if position is not None else farthest
            assert [e["name"] for e in events if e["kind"] == "safety"] == ["geofence"]
            assert 2.0 < farthest <= 3.0 + 0.3, farthest  # at the fence, with the vehicle's overshoot
        finally:
            pilot.close()


@pytest.mark.parametrize(("persona", "on_end", "mode"), [("px4", "land", Mode.LAND), ("ardupilot", "rtl", Mode.RTL)])
def test_a_stopping_agent_leaves_its_vehicle_in_a_hold_then_lands_or_returns(
    persona: str, on_end: str, mode: Mode
) -> None:

    port = free_port()
    with emulator("--persona", persona, "--tcp", f"127.0.0.1:{port}"):
        pilot = Pilot(f"tcpout://127.0.0.1:{port}", on_end=on_end)
        try:
            companion = pilot.agent.companion
            pilot.until(lambda: companion.flying, "flying")
            pilot.agent.end()
            pilot.sent.clear()
            pilot.until(lambda: companion.phase is Phase.ENDED, "ended", timeout_s=10.0)
            pilot.until(lambda: companion.state.mode is mode, f"in {mode}", timeout_s=5.0)
            assert "SET_POSITION_TARGET_LOCAL_NED" not in pilot.sent  # no setpoint once ending
            events = [e["name"] for e in pilot.agent.take_events() if e["kind"] == "phase"]
            assert events == ["ending", "ended"]
        finally:
            pilot.close()


def test_a_vehicle_away_from_its_start_is_not_armed() -> None:
    port = free_port()
    with emulator("--tcp", f"127.0.0.1:{port}"):
        pilot = Pilot(f"tcpout://127.0.0.1:{port}", start=(20.0, 0.0), start_tolerance_m=5.0)
        try:
            companion = pilot.agent.companion
            pilot.until(lambda: companion.phase is Phase.FAILED, "refused")
            assert "20.0 m from its start" in companion.failure and not companion.state.armed
        finally:
            pilot.close()
