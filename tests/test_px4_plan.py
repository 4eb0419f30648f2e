"""PX4 SITL that the harness starts (issue 30), without PX4: what a scenario may ask of it, the
plan the harness makes (instances, ports, command line, environment), and a PX4 that dies at
start. tests/test_px4_sitl.py flies the real one when PX4_SITL names its build folder."""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

import pytest

from agents.scenario import ScenarioError, parse_scenario
from contracts.errors import ConfigError
from harness.run import px4_sitl
from harness.run.firmware import FirmwareBinaries
from harness.run.launch import make_plan
from harness.run.px4_sitl import OFFBOARD_LOCAL, OFFBOARD_REMOTE, Px4Sitl

MIXED = """
name = "px4mix"
duration_s = 60.0
[environment]
size_m = [80.0, 80.0]
[agents]
policy = "builtin:pace"
max_speed = 3.0
[[vehicles]]
start = [0.0, -8.0]
target = [20.0, -8.0]
firmware = "px4-sitl"
[[vehicles]]
start = [0.0, 0.0]
target = [20.0, 0.0]
firmware = "px4-sitl"
[[vehicles]]
start = [0.0, 8.0]
target = [20.0, 8.0]
"""

SECOND = 'target = [20.0, 0.0]\nfirmware = "px4-sitl"'


def fake_px4(tmp_path: Path, script: str = "exit 3") -> Path:
    """A folder shaped like PX4's ``px4_sitl_default`` build: ``bin/px4`` and ``etc``."""
    build = tmp_path / "px4" / "build" / "px4_sitl_default"
    (build / "bin").mkdir(parents=True)
    (build / "etc" / "init.d-posix").mkdir(parents=True)
    (build / "etc" / "init.d-posix" / "rcS").write_text("# PX4's start-up script\n")
    px4 = build / "bin" / "px4"
    px4.write_text(f'#!/bin/sh\necho \'fake px4\' "$@" "home=$PX4_HOME_LAT,$PX4_HOME_LON"\n{script}\n')
    px4.chmod(0o755)
    return build


def test_a_px4_vehicle_flies_on_the_wall_clock_and_lockstep_is_refused() -> None:
    s = parse_scenario(MIXED)
    assert s.clock == "realtime" and [v.firmware for v in s.vehicles] == ["px4-sitl", "px4-sitl", None]
    with pytest.raises(ScenarioError) as refused:
        parse_scenario(MIXED.replace('name = "px4mix"', 'name = "px4mix"\nclock = "lockstep"'))
    assert "vehicles[0] is px4-sitl on PX4's SIH physics" in str(refused.value)


@pytest.mark.parametrize(
    "change, problem",
    [
        (("[environment]", "[environment]\nwind_mps = [2.0, 0.0, 0.0]"), "environment: vehicles[0] is px4-sitl"),
        (("[environment]", "[environment]\nposition_noise_m = 0.2"), "environment: vehicles[0] is px4-sitl"),
        ((SECOND, SECOND + "\npayload_kg = 0.2"), 'vehicles[1].payload_kg: not on physics = "sih"'),
        (("", '[[timeline]]\non = "arrival"\naction = "drop_payload"\nvehicles = [1, 2]\n'),
         "timeline[0].vehicles: vehicles[1] is px4-sitl"),
    ],
)  # fmt: skip
def test_what_px4s_sih_cannot_fly_is_refused(change: tuple[str, str], problem: str) -> None:
    old, new = change
    text = MIXED.replace(old, new, 1) if old else MIXED + new
    with pytest.raises(ScenarioError) as refused:
        parse_scenario(text)
    assert problem in str(refused.value)


def test_the_plan_gives_each_px4_its_instance_its_offboard_link_and_its_home(tmp_path: Path) -> None:
    build = fake_px4(tmp_path)
    s = parse_scenario(MIXED)
    plan = make_plan(s, tmp_path / "s.toml", tmp_path / "r.mcap", "px4mix", firmware=FirmwareBinaries(px4_sitl=build))
    assert [fw.index for fw in plan.firmware] == [0, 1] and plan.realtime
    assert len({fw.instance for fw in plan.firmware}) == 2
    for fw in plan.firmware:
        assert isinstance(fw, Px4Sitl)
        v = plan.scenario.vehicles[fw.index]
        assert v.mavlink is not None and v.mavlink.url == f"udpin://127.0.0.1:{OFFBOARD_REMOTE + fw.instance}"
        ((spec, up),) = plan.firmware_processes(fw)
        assert spec.argv == (str(build / "bin" / "px4"), "-i", str(fw.instance), "-d", str(build / "etc"))
        assert up == f"on udp port {OFFBOARD_LOCAL + fw.instance} remote port {OFFBOARD_REMOTE + fw.instance}"
        env = dict(spec.env)
        lat, lon, alt = plan.scenario.environment.origin.to_global(v.start[0], v.start[1], 0.0)
        assert env["PX4_SIM_MODEL"] == "sihsim_quadx" and env["PX4_SYS_AUTOSTART"] == "10040"
        assert (env["PX4_HOME_LAT"], env["PX4_HOME_LON"], env["PX4_HOME_ALT"]) == (repr(lat), repr(lon), repr(alt))
        assert spec.cwd == plan.logs / f"firmware_{fw.index}" and spec.name == f"firmware/{fw.index}"
        agent = plan.agent_config(fw.index)
        assert agent.mavlink == v.mavlink and agent.start == v.start and agent.realtime and not agent.firmware_truth
    assert plan.scenario.vehicles[2].mavlink is None  # the emulated one


ON_MODEL = MIXED.replace('firmware = "px4-sitl"', 'firmware = "px4-sitl"\nphysics = "model"')


def test_px4_on_the_model_flies_in_lockstep_with_wind_and_a_payload() -> None:
    text = ON_MODEL.replace('name = "px4mix"', 'name = "px4mix"\nclock = "lockstep"')
    text = text.replace("[environment]", "[environment]\nwind_mps = [2.0, 0.0, 0.0]").replace(
        SECOND, SECOND + "\npayload_kg = 0.2"
    )
    s = parse_scenario(text)
    assert s.clock == "lockstep" and [v.physics for v in s.vehicles] == ["model", "model", None]
    assert s.vehicles[1].payload_kg == 0.2 and not any(v.on_sih for v in s.vehicles)


@pytest.mark.parametrize(
    "change, problem",
    [
        (('firmware = "px4-sitl"', 'firmware = "ardupilot-sitl"\nphysics = "sih"'),
         "vehicles[0].physics: must be one of"),
        (('firmware = "px4-sitl"', 'physics = "model"'), "vehicles[0].physics: only with firmware ="),
        (('firmware = "px4-sitl"', 'firmware = "px4-sitl"\nphysics = "gazebo"'),
         "vehicles[0].physics: must be one of"),
    ],
)  # fmt: skip
def test_a_physics_the_firmware_cannot_fly_is_refused(change: tuple[str, str], problem: str) -> None:
    with pytest.raises(ScenarioError) as refused:
        parse_scenario(MIXED.replace(*change, 1))
    assert problem in str(refused.value)


def test_the_plan_starts_px4_on_the_model_after_its_physics_in_lockstep(tmp_path: Path) -> None:
    build = fake_px4(tmp_path)
    s = parse_scenario(ON_MODEL.replace('name = "px4mix"', 'name = "px4mix"\nclock = "lockstep"'))
    plan = make_plan(s, tmp_path / "s.toml", tmp_path / "r.mcap", "px4mix", firmware=FirmwareBinaries(px4_sitl=build))
    assert not plan.realtime
    for fw in plan.firmware:
        assert isinstance(fw, Px4Sitl) and fw.physics == "model"
        v = plan.scenario.vehicles[fw.index]
        (physics, physics_up), (px4, px4_up) = plan.firmware_processes(fw)
        lat, lon, alt = plan.scenario.environment.origin.to_global(v.start[0], v.start[1], 0.0)
        assert physics.argv[1:5] == ("-m", "vehicles", "--backend", "px4-hil") and physics_up == "physics on tcp"
        assert f"--instance={fw.instance}" in physics.argv and f"--home={lat!r},{lon!r},{alt!r}" in physics.argv
        assert f"--lockstep={plan.period_s!r}" in physics.argv and f"--id={fw.index}" in physics.argv
        env = dict(px4.env)
        assert env["PX4_SYS_AUTOSTART"] == "10016" and env["PX4_SIM_MODEL"] == "none_iris"
        assert "PX4_SIMULATOR" not in env  # so px4-rc.simulator starts simulator_mavlink on TCP 4560 + i
        assert px4_up == f"on udp port {OFFBOARD_LOCAL + fw.instance} remote port {OFFBOARD_REMOTE + fw.instance}"
        agent = plan.agent_config(fw.index)
        assert not agent.realtime and agent.firmware_truth


def test_without_a_build_folder_the_plan_says_what_to_set(tmp_path: Path) -> None:
    s = parse_scenario(MIXED)
    with pytest.raises(ConfigError, match="set PX4_SITL or firmware_path"):
        make_plan(s, tmp_path / "s.toml", tmp_path / "r.mcap", "px4mix")
    with pytest.raises(ConfigError, match="is no px4_sitl_default build folder"):
        make_plan(s, tmp_path / "s.toml", tmp_path / "r.mcap", "px4mix", firmware=FirmwareBinaries(px4_sitl=tmp_path))


def test_a_px4_instance_whose_ports_are_taken_is_skipped() -> None:
    first = px4_sitl.free_instances(1)[0]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as busy:
        busy.bind(("127.0.0.1", 18570 + first))  # its ground station link's port
        assert first not in px4_sitl.free_instances(2)


def test_a_px4_that_dies_at_start_fails_the_run_naming_its_log(tmp_path: Path) -> None:
    build = fake_px4(tmp_path)
    scenario = tmp_path / "px4mix.toml"
    scenario.write_text(MIXED)
    out = tmp_path / "r.mcap"
    done = subprocess.run(
        [sys.executable, "-m", "harness.cli", "run", str(scenario), "--out", str(out), "--px4", str(build)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 3, done.stderr[-2000:]
    assert "firmware/0 exited with code 3" in done.stderr and "firmware_0.log" in done.stderr
    log = (out.with_suffix(".logs") / "firmware_0.log").read_text()
    assert "fake px4 -i" in log and "-d " + str(build / "etc") in log and "home=" in log
