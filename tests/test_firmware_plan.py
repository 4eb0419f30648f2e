"""Firmware the harness starts on the identified model (issue 18), without firmware: what the
scenario says, the plan the harness makes of it (instances, ports, command lines) and a firmware
that dies at start. tests/test_sitl_json.py flies the real one when ARDUPILOT_SITL is set."""

from __future__ import annotations

import dataclasses
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from agents.scenario import ScenarioError, load_scenario, parse_scenario
from contracts.errors import ConfigError
from harness.recording.run_facts import METADATA_NAME, RunFacts
from harness.recording.writer import McapWriter
from harness.run.firmware import JSON_BASE, PHYSICS_UP, SERIAL0_BASE, ArduPilotSitl, FirmwareBinaries, free_instances
from harness.run.launch import make_plan

SCENARIO = Path(__file__).parent / "scenarios" / "sitl_json3.toml"
BASE = """
name = "fw"
duration_s = 30.0
[environment]
size_m = [60.0, 60.0]
[agents]
max_speed = 3.0
[[vehicles]]
start = [0.0, 0.0]
target = [10.0, 0.0]
"""


def fake_firmware(tmp_path: Path, script: str = "exit 3") -> Path:
    """An executable where SITL's binary would be, with the defaults file of its source tree."""
    binary = tmp_path / "ardupilot" / "build" / "sitl" / "bin" / "arducopter"
    binary.parent.mkdir(parents=True)
    binary.write_text(f"#!/bin/sh\necho 'fake firmware' \"$@\"\n{script}\n")
    binary.chmod(0o755)
    defaults = tmp_path / "ardupilot" / "Tools" / "autotest" / "default_params" / "copter.parm"
    defaults.parent.mkdir(parents=True)
    defaults.write_text("FRAME_CLASS 1\n")
    return binary


def test_a_firmware_vehicle_is_an_autopilot_flown_on_the_wall_clock() -> None:
    s = load_scenario(SCENARIO)
    assert s.clock == "realtime" and all(v.external and v.firmware == "ardupilot-sitl" for v in s.vehicles)
    assert s.vehicles[1].payload_kg == 0.2 and s.vehicles[0].mavlink is None  # the run gives it its URL


@pytest.mark.parametrize(
    "extra, problem",
    [
        ('firmware = "px5-sitl"', "vehicles[0].firmware: must be one of ardupilot-sitl, px4-sitl"),
        ('firmware = "ardupilot-sitl"\npersona = "px4"', "vehicles[0].persona: not with firmware"),
        ('firmware = "ardupilot-sitl"\nmavlink = "udpin://0.0.0.0:14550"', "vehicles[0].mavlink: not with firmware"),
        ('firmware_path = "arducopter"', "vehicles[0].firmware_path: only with firmware"),
        ('firmware = "ardupilot-sitl"\nfirmware_path = 3', "vehicles[0].firmware_path: must be a string"),
    ],
)
def test_a_firmware_entry_is_checked(extra: str, problem: str) -> None:
    with pytest.raises(ScenarioError) as refused:
        parse_scenario(BASE + extra + "\n")
    assert problem in str(refused.value)


def test_firmware_may_run_in_lockstep_and_an_autopilot_at_a_url_may_not() -> None:
    lockstep = BASE.replace('name = "fw"', 'name = "fw"\nclock = "lockstep"')
    assert parse_scenario(lockstep + 'firmware = "ardupilot-sitl"\n').clock == "lockstep"
    with pytest.raises(ScenarioError) as refused:
        parse_scenario(lockstep + 'mavlink = "udpin://0.0.0.0:14550"\n')
    assert "is an autopilot at a URL" in str(refused.value)


def test_in_lockstep_the_physics_holds_the_firmware_at_each_tick_and_the_agent_waits_for_its_truth(
    tmp_path: Path,
) -> None:
    binary = fake_firmware(tmp_path)
    s = dataclasses.replace(load_scenario(SCENARIO), clock="lockstep")
    plan = make_plan(s, SCENARIO, tmp_path / "r.mcap", "fw3", firmware=FirmwareBinaries(ardupilot_sitl=binary))
    assert not plan.realtime
    fw = plan.firmware[1]
    assert isinstance(fw, ArduPilotSitl)
    (physics, _), (firmware, _) = plan.firmware_processes(fw)
    assert f"--lockstep={plan.period_s!r}" in physics.argv and "--offset=-20.0,0.0" in physics.argv
    assert firmware.argv[firmware.argv.index("--speedup") + 1] == "1000"  # the run's clock paces it
    assert firmware.argv[firmware.argv.index("--start-time") + 1] == "1767225600"  # no wall clock in its GPS time
    assert "--wipe" in firmware.argv  # nothing of an earlier run into the same folder
    extra = Path(firmware.argv[firmware.argv.index("--defaults") + 1].split(",")[1])
    assert "LOG_BACKEND_TYPE 0\n" in extra.read_text()  # no log writer thread beside the main loop
    assert dict(firmware.env)["GLIBC_TUNABLES"] == "glibc.cpu.hwcaps=-AVX2,-FMA,-FMA4"  # libm's bits, any CPU
    agent = plan.agent_config(fw.index)
    assert agent.firmware_truth and agent.lockstep and agent.mavlink == fw.url
    with pytest.raises(ConfigError, match="no --group"):
        make_plan(
            s, SCENARIO, tmp_path / "r.mcap", "fw3", firmware=FirmwareBinaries(ardupilot_sitl=binary), group_size=3
        )


def test_firmware_path_is_found_next_to_the_scenario(tmp_path: Path) -> None:
    path = tmp_path / "s.toml"
    path.write_text(BASE + 'firmware = "ardupilot-sitl"\nfirmware_path = "bin/arducopter"\n')
    assert load_scenario(path).vehicles[0].firmware_path == tmp_path / "bin" / "arducopter"


def test_the_plan_gives_each_firmware_its_own_instance_url_and_command_lines(tmp_path: Path) -> None:
    binary = fake_firmware(tmp_path)
    plan = make_plan(
        load_scenario(SCENARIO), SCENARIO, tmp_path / "r.mcap", "fw3", firmware=FirmwareBinaries(ardupilot_sitl=binary)
    )
    instances = [fw.instance for fw in plan.firmware]
    assert len(set(instances)) == 3 and plan.realtime
    for fw, v in zip(plan.firmware, plan.scenario.vehicles):
        assert isinstance(fw, ArduPilotSitl)
        assert v.mavlink is not None and v.mavlink.url == f"tcpout://127.0.0.1:{SERIAL0_BASE + 10 * fw.instance}"
        (physics, physics_up), (firmware, firmware_up) = plan.firmware_processes(fw)
        assert physics_up == PHYSICS_UP and firmware_up == f"SERIAL0 on TCP port {SERIAL0_BASE + 10 * fw.instance}"
        assert physics.name == f"physics/{fw.index}" and f"--instance={fw.instance}" in physics.argv
        assert f"--payload={v.payload_kg!r}" in physics.argv and f"--seed={plan.seed + fw.index}" in physics.argv
        assert firmware.argv[:3] == (str(binary), "--model", "JSON:127.0.0.1") and f"-I{fw.instance}" in firmware.argv
        home = plan.scenario.environment.origin.to_global(v.start[0], v.start[1], 0.0)
        assert firmware.argv[firmware.argv.index("--home") + 1] == f"{home[0]!r},{home[1]!r},{home[2]!r},0"
        assert firmware.cwd == plan.logs / f"firmware_{fw.index}" and "--gripper=9" in physics.argv
        extra = (firmware.cwd / "swarm.parm").resolve()  # a servo gripper on output 9, for drop_payload
        assert firmware.argv[firmware.argv.index("--defaults") + 1] == f"{fw.defaults},{extra}"
        assert extra.read_text() == "GRIP_ENABLE 1\nGRIP_TYPE 1\nSERVO9_FUNCTION 28\n"
        agent = plan.agent_config(fw.index)
        assert agent.mavlink == v.mavlink and agent.start == v.start  # flown as any autopilot


def test_without_a_binary_the_plan_says_what_to_set(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="set ARDUPILOT_SITL or firmware_path"):
        make_plan(load_scenario(SCENARIO), SCENARIO, tmp_path / "r.mcap", "fw3")
    with pytest.raises(ConfigError, match="no SITL defaults"):
        lone = tmp_path / "arducopter"
        lone.write_text("")
        make_plan(
            load_scenario(SCENARIO),
            SCENARIO,
            tmp_path / "r.mcap",
            "fw3",
            firmware=FirmwareBinaries(ardupilot_sitl=lone),
        )


def test_an_instance_whose_ports_are_taken_is_skipped() -> None:
    first = free_instances(1)[0]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as busy:
        busy.bind(("127.0.0.1", JSON_BASE + 10 * first))
        assert first not in free_instances(3)


def test_a_firmware_that_dies_at_start_fails_the_run_naming_its_log(tmp_path: Path) -> None:
    binary = fake_firmware(tmp_path)
    out = tmp_path / "r.mcap"
    done = subprocess.run(
        [sys.executable, "-m", "harness.cli", "run", str(SCENARIO), "--out", str(out), "--firmware", str(binary)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode != 0
    assert "firmware/0" in done.stderr, done.stderr[-2000:]
    assert "firmware/0 exited with code 3" in done.stderr and "firmware_0.log" in done.stderr
    log = out.with_suffix(".logs") / "firmware_0.log"
    assert "fake firmware --model JSON:127.0.0.1" in log.read_text()


def _firmware_recording(path: Path) -> None:
    """A lockstep recording whose scenario names firmware (what ``swarm rerun`` reads of it)."""
    scenario = BASE.replace('name = "fw"', 'name = "fw"\nclock = "lockstep"') + 'firmware = "ardupilot-sitl"\n'
    facts = RunFacts(
        scenario="fw",
        seed=1,
        clock="lockstep",
        software_version="test",
        period_s=0.1,
        duration_s=30.0,
        group_size=1,
        vehicles=1,
        policy="builtin:pace",
        run_id="fwre",
    )
    with McapWriter(path) as rec:
        rec.metadata(METADATA_NAME, facts.to_metadata())
        rec.attach("scenario.toml", "application/toml", scenario.encode())


@pytest.mark.parametrize("given", ["--firmware", "ARDUPILOT_SITL"])
def test_a_rerun_of_a_firmware_recording_starts_the_firmware_it_is_given(tmp_path: Path, given: str) -> None:
    """``swarm rerun`` takes the binary as ``swarm run`` does: ``--firmware``, else
    ``$ARDUPILOT_SITL`` (it once passed none, and refused with "set ARDUPILOT_SITL")."""
    binary = fake_firmware(tmp_path)
    recording = tmp_path / "fw.mcap"
    _firmware_recording(recording)
    command = [sys.executable, "-m", "harness.cli", "rerun", str(recording)]
    env = {k: v for k, v in os.environ.items() if k != "ARDUPILOT_SITL"}
    if given == "--firmware":
        command += ["--firmware", str(binary)]
    else:
        env["ARDUPILOT_SITL"] = str(binary)
    done = subprocess.run(command, capture_output=True, text=True, timeout=120, env=env)
    assert "set ARDUPILOT_SITL" not in done.stderr, done.stderr[-2000:]
    assert "firmware/0 exited with code 3" in done.stderr, done.stderr[-2000:]
    assert done.returncode == 3


def test_in_lockstep_a_firmwares_commands_are_sent_before_the_state_that_lets_it_run_on() -> None:
    """The state an agent of firmware publishes releases its firmware to the next tick (the
    physics' ``TickGate``); its commands of the tick must be in the firmware's link by then, or a
    re-run differs by when they arrived: the agent waits until the firmware's kernel has them
    (``in_flight``). An emulated vehicle's datagram, its clock, goes last."""
    from agents.companion.process import AgentHost

    said: list[str] = []

    class Link:
        def __init__(self, name: str) -> None:
            self.name, self.unacknowledged = name, 0

        def flush(self, always: bool = False) -> None:
            said.append(f"send {self.name}")
            self.unacknowledged = 2  # the firmware's kernel takes them in two looks

        def in_flight(self) -> int:
            self.unacknowledged -= 1
            if self.unacknowledged == 0:
                said.append(f"in the socket of {self.name}")
            return max(self.unacknowledged, 0)

    class Agent:
        def __init__(self, i: int) -> None:
            self.link = Link(f"firmware {i}")

        def publish(self, now_ns: int, state: bytes) -> None:
            said.append(f"state {state.decode()}")

    host = AgentHost.__new__(AgentHost)  # its tick's last step alone, without a bus
    host.agents = {0: Agent(0), 1: Agent(1)}  # type: ignore[dict-item]  # stand-ins: flush, publish
    host._udp = {1: Link("emulated 1")}  # type: ignore[dict-item]
    host.undelivered, host._bundles = {}, {}
    host._finish_tick({0: 5, 1: 5}, {0: b"0", 1: b"1"})
    assert said == ["send firmware 0", "in the socket of firmware 0", "state 0", "state 1", "send emulated 1"]
    assert host.undelivered == {}
