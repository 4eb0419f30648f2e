"""Every process config writes its command line and reads it back equal, field by field; the
launcher's argv is exactly what the process parses; bad values are refused with the flag named."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import pytest

from agents.companion.config import AgentConfig, AgentProcessConfig
from contracts.argv import ArgvConfig, read_group, write_group
from contracts.errors import ConfigError
from contracts.faults import BatteryFault, FaultPlan, GpsLoss, LinkFault, Window
from contracts.geo import Home
from contracts.mavlink_url import parse_url
from harness.recording.recorder import RecorderConfig
from vehicles.config import VehicleOptions, VehicleProcessConfig
from vehicles.dynamics.options import DisturbanceOptions
from vehicles.firmware_physics.ardupilot_json import JsonBackendConfig
from vehicles.firmware_physics.run_link import RunLinkOptions

VEHICLE = VehicleOptions(
    id=7,
    persona="ardupilot",
    bind=("0.0.0.0", 15001),
    target=("10.0.0.2", 15002),
    home=Home(-35.363261, 149.165230, 584.0),
    payload_kg=0.25,
    update_hz=20.0,
    disturbance=DisturbanceOptions(
        wind_ned=(-1.5, 2.0, 0.125), gust_mps=0.5, position_noise_m=0.1, velocity_noise_mps=0.05, seed=-3
    ),
    tcp=("127.0.0.1", 5760),
    serial=("/dev/ttyUSB0", 115200),
    offset_ne=(-12.5, 40.0),
    params=Path("copter params/my copter.parm"),
    signing_key=Path("/etc/swarm/vehicle.key"),
    faults=FaultPlan(
        link=(LinkFault(Window(2_000_000_000, 5_000_000_000), 0.25, 300_000_000),),
        gps=(GpsLoss(Window(7_000_000_000)),),
        battery=(BatteryFault(9_000_000_000, 0.125),),
    ),
)
AGENT = AgentConfig(
    id=4,
    bus="tcp/127.0.0.1:7999",
    run="r9",
    bind=("127.0.0.1", 16000),
    vehicle=("127.0.0.1", 16001),
    origin=Home(-35.36, 149.17, 600.5),
    altitude_m=-2.0,
    policy="builtin:pace",
    max_speed=12.0,
    observation_range_m=75.0,
    neighbours=0,
    decision_hz=20.0,
    realtime=True,
    mavlink=parse_url("tcpout://127.0.0.1:5760"),
    vehicle_system_id=42,
    listen="tcp/127.0.0.1:0",
    target=(-30.5, 12.25),
    start=(4.0, -5.0),
    start_tolerance_m=2.5,
    on_end="rtl",
    swarm_size=5,
    start_wait_s=30.0,
    fence_m=(60.0, 45.5),
    max_altitude_m=30.0,
    speed_limit_mps=7.5,
    epoch_ns=1_700_000_000_123_456_789,
    signing_key=Path("keys/swarm key.hex"),
    faults=FaultPlan(link=(LinkFault(Window(1_000_000_000), 0.5, 200_000_000),)),
)


LOCKSTEP_AGENT = dataclasses.replace(AGENT, realtime=False, mavlink=None, vehicle_system_id=None)
FIRMWARE_AGENT = dataclasses.replace(AGENT, realtime=False, firmware_truth=True, record_link=True)
JSON_PHYSICS = JsonBackendConfig(
    instance=3,
    bind=("127.0.0.1", 9999),
    frame="hexa-x",
    gripper=9,
    payload_kg=0.25,
    disturbance=DisturbanceOptions(
        wind_ned=(1.0, -2.0, 0.5), gust_mps=0.3, position_noise_m=0.1, velocity_noise_mps=0.05, seed=9
    ),
    duration_s=20.0,
    link=RunLinkOptions(bus="tcp/127.0.0.1:7003", run="r4", id=2, lockstep_s=0.1, offset_ne=(-20.0, 8.0), epoch_ns=17),
    exit_with_parent=True,
)


def _samples(tmp: Path) -> list[ArgvConfig]:
    group = tmp / "group.json"
    return [
        VEHICLE,
        VehicleProcessConfig(
            vehicle=VEHICLE,
            duration_s=12.5,
            bus="tcp/127.0.0.1:7001",
            run="r2",
            lockstep_s=0.05,
            epoch_ns=42,
            exit_with_parent=True,
            group=group,
        ),
        AGENT,
        FIRMWARE_AGENT,
        JSON_PHYSICS,
        AgentProcessConfig(agent=LOCKSTEP_AGENT, exit_with_parent=True, group=group),
        AgentProcessConfig(agent=AGENT, scenario=tmp / "swarm.toml"),
        RecorderConfig(
            bus="tcp/127.0.0.1:7002",
            run="r3",
            out=tmp / "out.mcap",
            goal_radius_m=3.5,
            members=12,
            metadata={"run": {"seed": "7", "scenario": "demo"}},
            attach=("a.toml=/x/a.toml", "p=/y=z"),
            exit_with_parent=True,
        ),
    ]


def _argv_fields(config: ArgvConfig) -> list[dataclasses.Field]:
    return [f for f in dataclasses.fields(config) if "argv" in f.metadata]  # type: ignore[arg-type]


def test_every_config_round_trips_through_its_command_line(tmp_path: Path) -> None:
    for config in _samples(tmp_path):
        assert type(config).from_args(config.to_argv()) == config, type(config).__name__


def test_the_samples_set_every_field_away_from_its_default(tmp_path: Path) -> None:
    """So the round trip checks every field, including one added later without a sample value
    (in some sample of its config: fields that exclude each other need two)."""
    unset: dict[str, set[str]] = {}
    for config in _samples(tmp_path):
        at_default = set()
        for f in _argv_fields(config):
            if f.default is not dataclasses.MISSING:
                default = f.default
            elif f.default_factory is not dataclasses.MISSING:
                default = f.default_factory()
            else:
                continue  # a required flag: every round trip has it
            if getattr(config, f.name) == default:
                at_default.add(f.name)
        name = type(config).__name__
        unset[name] = unset.get(name, at_default) & at_default
    assert all(not fields for fields in unset.values()), {k: v for k, v in unset.items() if v}


def test_defaults_write_a_command_line_that_reads_back_to_them() -> None:
    for config in (
        VehicleOptions(),
        VehicleProcessConfig(),
        AgentConfig(bus="tcp/127.0.0.1:1"),
        RecorderConfig(bus="b", run="r", out=Path("o.mcap")),
    ):
        assert type(config).from_args(config.to_argv()) == config


def test_negative_values_are_written_so_that_argparse_cannot_take_them_for_flags() -> None:
    argv = VEHICLE.to_argv()
    assert "--home=-35.363261,149.16523,584.0" in argv and all(a.startswith("--") for a in argv)


def test_group_files_hold_each_members_command_line(tmp_path: Path) -> None:
    members = [dataclasses.replace(VEHICLE, id=i) for i in range(3)]
    write_group(tmp_path / "g.json", list[ArgvConfig](members))
    assert read_group(tmp_path / "g.json", VehicleOptions) == tuple(members)
    process = VehicleProcessConfig(vehicle=members[0], bus="b", lockstep_s=0.1, group=tmp_path / "g.json")
    assert process.members() == tuple(members)
    (tmp_path / "bad.json").write_text('{"not": "a list"}')
    with pytest.raises(ConfigError, match="bad.json"):
        read_group(tmp_path / "bad.json", VehicleOptions)


@pytest.mark.parametrize(
    "config, argv, message",
    [
        (VehicleOptions, ["--persona=inav"], "persona"),
        (VehicleOptions, ["--gust=-1"], "--gust"),
        (VehicleProcessConfig, ["--lockstep=0.1"], "--lockstep needs --bus"),
        (VehicleProcessConfig, ["--bus=b", "--group=g.json"], "--group needs --lockstep"),
        (AgentConfig, ["--id=3"], "--bus"),
        (AgentConfig, ["--bus=b", "--max-speed=0"], "max_speed"),
        (AgentProcessConfig, ["--bus=b", "--realtime", "--group=g.json"], "--group is for lockstep"),
        (AgentConfig, ["--bus=b", "--mavlink=udpin://0.0.0.0:14550"], "needs --realtime"),
        (AgentConfig, ["--bus=b", "--realtime", "--vehicle-system-id=3"], "only with --mavlink"),
        (AgentConfig, ["--bus=b", "--firmware-truth"], "for firmware at --mavlink in lockstep"),
        (JsonBackendConfig, ["--lockstep=0.1"], "--lockstep needs --bus"),
        (JsonBackendConfig, ["--frame=tri"], "unknown frame"),
        (RecorderConfig, ["--bus=b", "--run=r", "--out=o", "--attach=nameonly"], "NAME=PATH"),
        (RecorderConfig, ["--bus=b", "--run=r", "--out=o", '--metadata={"run": {"seed": 7}}'], "string"),
    ],
)
def test_a_bad_value_is_refused_naming_what_is_wrong(config: type[ArgvConfig], argv: list[str], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        config.from_args(argv)


@pytest.mark.parametrize(
    "argv",
    [
        ["--home=1,2"],
        ["--bind=nohost"],
        ["--wind=1,2,x"],
        ["--id=three"],
        ["--payload=nan"],
        ["--update-hz=inf"],
        ["--wind=0,nan,0"],
        ["--bind=h:70000"],
    ],
)
def test_a_malformed_value_is_a_usage_error(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_:
        VehicleOptions.from_args(argv)
    assert exit_.value.code == 2 and "error" in capsys.readouterr().err


def test_the_launchers_argv_is_what_the_processes_parse(tmp_path: Path) -> None:
    """A planned run's recorder, agent and vehicle command lines, parsed back by the processes' own
    configs, give the plan's configs (the real ``main``s parse with the same classes)."""
    from harness.run.launch import make_plan
    from harness.scenarios.bundled import bundled

    scenario_file = tmp_path / "s.toml"
    scenario_file.write_text("")
    plan = make_plan(bundled("demo"), scenario_file, tmp_path / "r.mcap", "r1", logs=tmp_path, group_size=2)
    group = plan.groups()[0]
    agents, vehicles = plan.agents(group).argv, plan.vehicles(group).argv
    assert agents[1:3] == ("-m", "agents") and vehicles[1:3] == ("-m", "vehicles")
    assert AgentProcessConfig.from_args(agents[3:]).members() == tuple(plan.agent_config(i) for i in group)
    assert VehicleProcessConfig.from_args(vehicles[3:]).members() == tuple(plan.vehicle_options(i) for i in group)
    recorder = RecorderConfig.from_args(plan.recorder().argv[3:])
    assert recorder.metadata == plan.metadata() and recorder.out == tmp_path / "r.mcap"


def test_a_process_refuses_a_bad_command_line_with_exit_code_2() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "vehicles", "--persona", "inav"], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 2 and "persona" in out.stderr


def test_run_facts_round_trip_through_the_metadata_record_and_name_a_bad_one() -> None:
    from harness.recording.run_facts import RunFacts, RunFactsError

    facts = RunFacts(
        scenario="crossing3",
        seed=-4,
        clock="realtime",
        software_version="0.1.0",
        period_s=0.1,
        duration_s=12.5,
        group_size=25,
        vehicles=50,
        policy="bundled:navigation",
        run_id="r7",
    )
    assert RunFacts.from_metadata(facts.to_metadata()) == facts and not facts.lockstep
    values = facts.to_metadata()
    with pytest.raises(RunFactsError, match="'seed'"):
        RunFacts.from_metadata({k: v for k, v in values.items() if k != "seed"})
    with pytest.raises(RunFactsError, match="clock"):
        RunFacts.from_metadata({**values, "clock": "sometimes"})
    with pytest.raises(RunFactsError, match="parse"):
        RunFacts.from_metadata({**values, "period_s": "fast"})
