"""``swarm run --group auto`` (issue 31, part 1): a process each while there are no more vehicles
than cores, else as many groups as cores; a process each where a run cannot group; and the same
recording whatever the grouping."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from agents.scenario import parse_scenario
from contracts.errors import ConfigError
from harness.run.grouping import choose, parse_group
from harness.run.launch import make_plan, member_names
from harness.scenarios.bundled import bundled


@pytest.mark.parametrize(
    ("vehicles", "cores", "size"),
    [(1, 2, 1), (3, 2, 2), (50, 2, 25), (100, 2, 50), (8, 16, 1), (16, 16, 1), (17, 16, 2), (50, 16, 4)]
    + [(200, 16, 13), (3, 1, 3)],
)
def test_auto_groups_by_the_cores(vehicles: int, cores: int, size: int) -> None:
    chosen = choose(vehicles, cores)
    assert chosen.size == size
    processes = len(range(0, vehicles, size))
    assert processes <= cores  # never more vehicle processes than cores once it groups
    assert chosen.why.startswith("a process each" if size == 1 else f"grouped by {size}")


def test_a_run_that_cannot_group_runs_a_process_each_and_says_why() -> None:
    chosen = choose(50, 2, "a run on the wall clock serves one vehicle (and one agent) per process")
    assert chosen.size == 1 and "wall clock" in chosen.why


@pytest.mark.parametrize(("text", "size"), [("auto", None), ("1", 1), ("25", 25)])
def test_group_option(text: str, size: int | None) -> None:
    assert parse_group(text) == size


@pytest.mark.parametrize("text", ["0", "-3", "two", "", "2.5"])
def test_a_bad_group_option_is_refused(text: str) -> None:
    with pytest.raises(ValueError, match="--group"):
        parse_group(text)


def test_member_names() -> None:
    assert member_names("agents/0-2") == ["agent/0", "agent/1", "agent/2"]
    assert member_names("vehicles/25-26") == ["vehicle/25", "vehicle/26"]
    assert member_names("vehicle/3") == ["vehicle/3"]
    assert member_names("recorder") == ["recorder"]
    assert member_names("physics/0") == ["physics/0"]


def test_the_plan_groups_by_auto_and_refuses_a_group_where_it_cannot(tmp_path: Path) -> None:
    scenario_file = tmp_path / "s.toml"
    scenario_file.write_text("")
    swarm = bundled("swarm_50")
    plan = make_plan(swarm, scenario_file, tmp_path / "r.mcap", "g", logs=tmp_path, group_size=None, cores=2)
    assert plan.group_size == 25 and [len(g) for g in plan.groups()] == [25, 25]
    assert plan.facts().group_size == 25
    out = tmp_path / "r.mcap"
    on_the_wall = make_plan(swarm, scenario_file, out, "g", realtime=True, logs=tmp_path, group_size=None)
    assert on_the_wall.group_size == 1 and "wall clock" in on_the_wall.grouping.why
    with pytest.raises(ConfigError, match="wall clock.*no --group 5"):
        make_plan(swarm, scenario_file, tmp_path / "r.mcap", "g", realtime=True, logs=tmp_path, group_size=5)
    text = (Path(__file__).resolve().parent / "scenarios" / "faults4.toml").read_text()
    faulty = parse_scenario(text + KILL)
    chosen = make_plan(faulty, scenario_file, out, "g", logs=tmp_path, group_size=None, cores=1)
    assert chosen.group_size == 1 and "kills or freezes" in chosen.grouping.why
    assert make_plan(faulty, scenario_file, out, "g", logs=tmp_path, group_size=2).group_size == 2  # on purpose
    with pytest.raises(ConfigError, match=">= 1"):
        make_plan(swarm, scenario_file, tmp_path / "r.mcap", "g", logs=tmp_path, group_size=0)


KILL = """
[[timeline]]
action = "kill"
process = "agent"
vehicles = [1]
at_s = 8.0
"""


def swarm(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "harness.cli", *args], capture_output=True, text=True, timeout=timeout)


@pytest.mark.slow  # 50 vehicles twice, once a process each: about 2 minutes on 2 cores
def test_a_large_swarm_grouped_by_auto_reruns_equal_a_process_each(tmp_path: Path) -> None:
    out = tmp_path / "auto.mcap"
    run = swarm("run", "swarm_50", "--duration", "2", "--cores", "2", "--quiet", "--out", str(out))
    assert run.returncode == 0, run.stderr
    assert "grouped by 25: 50 vehicles in 2 vehicle and 2 agent processes on 2 cores" in run.stderr.splitlines()[0]
    again = swarm("rerun", str(out), "--group", "1")
    assert again.returncode == 0, again.stdout + again.stderr
    assert "EQUAL" in again.stdout


def test_a_bad_cores_option_starts_nothing(tmp_path: Path) -> None:
    run = swarm("run", "demo", "--cores", "0", "--out", str(tmp_path / "r.mcap"), timeout=60)
    assert run.returncode == 2 and "--cores" in run.stderr
    assert not (tmp_path / "r.mcap").exists()
