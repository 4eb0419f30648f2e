"""Scenario files: the bundled paper cases, and errors that name file, field, line and reason."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from agents.scenario import ScenarioError, formation, load_scenario, parse_scenario
from harness.scenarios.bundled import DEMO, bundled, bundled_names

MINIMAL = """
name = "t"
duration_s = 10.0
[environment]
size_m = [100.0, 100.0]
[agents]
max_speed = 2.0
[[vehicles]]
start = [0.0, 0.0]
target = [10.0, 0.0]
"""


def problems(text: str) -> list[tuple[str, int | None, str]]:
    with pytest.raises(ScenarioError) as err:
        parse_scenario(text, "bad.toml")
    assert str(err.value).startswith(f"{len(err.value.problems)} problem(s) in bad.toml")
    return [(p.field, p.line, p.reason) for p in err.value.problems]


def test_every_paper_case_is_bundled_and_random_50_beside_them() -> None:
    assert set(bundled_names()) == {
        "training",
        "high_speed",
        "goal_distances",
        "load_dropoff",
        "triangle_6",
        "line_10",
        "swarm_50",
        "random_50",  # beyond the paper: swarm eval's random N=50 as a scenario (issue 17)
        "conflict_20",  # and its symmetric conflict of 20 (issue 32)
    }
    assert bundled("demo").name == DEMO


def test_bundled_cases_match_the_paper() -> None:
    training, fast = bundled("training"), bundled("high_speed")
    assert len(training.vehicles) == 3 and training.agents.max_speed == 1.0
    assert all(math.dist(v.start, v.target) == pytest.approx(80.0) for v in training.vehicles)
    assert fast.agents.max_speed == 12.0
    distances = sorted(math.dist(v.start, v.target) for v in bundled("goal_distances").vehicles)
    assert distances == [40.0, 60.0, 80.0] and bundled("goal_distances").agents.max_speed == 8.0
    drop = bundled("load_dropoff")
    assert [v.payload_kg for v in drop.vehicles] == pytest.approx([0.14, 0.28, 0.42])  # 10/20/30 % of 1.4 kg
    assert sorted(math.dist(v.start, v.target) for v in drop.vehicles) == [50.0, 70.0, 90.0]
    assert [e.action for e in drop.timeline] == ["drop_payload", "new_target"]
    legs = sorted(math.dist(v.target, t) for v, t in zip(drop.vehicles, drop.timeline[1].targets))
    assert legs == [80.0, 100.0, 120.0]
    assert len(bundled("triangle_6").vehicles) == 6
    line = bundled("line_10")
    assert len(line.vehicles) == 10 and {v.start[0] for v in line.vehicles} == {-40.0, 40.0}
    assert {v.target[0] for v in line.vehicles} == {0.0}
    swarm = bundled("swarm_50")
    assert len(swarm.vehicles) == 50 and len({v.target for v in swarm.vehicles}) == 50
    for s in (training, fast, drop, swarm):
        assert s.clock == "lockstep" and s.goal_radius_m == 2.0


def test_minimal_scenario_gets_the_defaults() -> None:
    s = parse_scenario(MINIMAL)
    assert s.seed == 0 and s.clock == "lockstep" and s.goal_radius_m == 2.0
    assert s.agents.policy == "bundled:navigation" and s.agents.neighbours == 2 and s.agents.decision_hz == 10.0
    assert s.vehicles[0].persona == "px4" and s.environment.altitude_m == 10.0


def test_unknown_field_is_named_with_its_line() -> None:
    text = MINIMAL + "paylaod_kg = 0.1\n"
    assert problems(text) == [
        (
            "vehicles[0].paylaod_kg",
            11,
            "unknown field (known: firmware, firmware_path, mavlink, payload_kg, persona, physics, start, "
            "system_id, target)",
        )
    ]


def test_every_problem_is_reported_at_once() -> None:
    text = MINIMAL.replace("max_speed = 2.0", "max_speed = -1\nneighbours = 1.5").replace(
        "target = [10.0, 0.0]", 'target = [80.0, 0.0]\npersona = "betaflight"'
    )
    found = {f: r for f, _, r in problems(text)}
    assert found["agents.max_speed"] == "must be in [0.1, 30], got -1"
    assert found["agents.neighbours"] == "must be an integer, got 1.5"
    assert found["vehicles[0].target"] == "[80.0, 0.0] is outside the 100 x 100 m environment"
    assert found["vehicles[0].persona"].startswith("must be one of")


def test_missing_required_fields() -> None:
    found = {f for f, _, _ in problems('name = "x"\n')}
    assert {"duration_s", "environment", "agents", "vehicles", "agents.max_speed"} <= found


def test_syntax_error_names_the_line() -> None:
    assert problems('name = "x"\nseed = = 3\n')[0][:2] == ("(syntax)", 2)


def test_vehicles_too_close_at_the_start() -> None:
    text = MINIMAL + "[[vehicles]]\nstart = [0.5, 0.0]\ntarget = [20.0, 0.0]\n"
    assert ("vehicles[1].start", 12, "within 1 m of vehicles[0].start") in problems(text)


def test_list_and_fleet_are_exclusive() -> None:
    text = (
        MINIMAL + '[fleet]\ncount = 3\nstart = { layout = "line", center = [0, 0] }\n'
        'target = { layout = "line", center = [20, 0] }\n'
    )
    assert ("vehicles", None, "give either [[vehicles]] entries or one [fleet] table") in problems(text)


def test_timeline_checks() -> None:
    text = (
        MINIMAL + '[[timeline]]\naction = "new_target"\non = "arrival"\n'
        '[[timeline]]\naction = "explode"\nat_s = 5.0\nvehicles = [3]\n'
    )
    found = {f: r for f, _, r in problems(text)}
    assert found["timeline[0].targets"] == "needs one target per listed vehicle (1), got 0"
    assert found["timeline[1].action"].startswith("must be one of drop_payload, new_target")
    assert found["timeline[1].vehicles"] == "must list vehicle indices in 0..0, got [3]"


def test_policy_files_are_resolved_next_to_the_scenario(tmp_path: Path) -> None:
    (tmp_path / "actor.npz").write_bytes(b"x")
    (tmp_path / "s.toml").write_text(MINIMAL.replace("max_speed = 2.0", 'max_speed = 2.0\npolicy = "actor.npz"'))
    assert load_scenario(tmp_path / "s.toml").agents.policy == str(tmp_path / "actor.npz")
    (tmp_path / "t.toml").write_text(MINIMAL.replace("max_speed = 2.0", 'max_speed = 2.0\npolicy = "none.npz"'))
    with pytest.raises(ScenarioError, match="t.toml:8: agents.policy: policy file .* does not exist"):
        load_scenario(tmp_path / "t.toml")


def test_unreadable_file() -> None:
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario("/nonexistent/scenario.toml")


@pytest.mark.parametrize("kind", ["grid", "line", "circle"])
def test_formations_are_distinct_and_centred(kind: str) -> None:
    pts = formation(kind, 12, (5.0, -3.0), 4.0, 20.0, math.radians(90.0))
    assert len(set(pts)) == 12
    assert sum(p[0] for p in pts) / 12 == pytest.approx(5.0)
    assert sum(p[1] for p in pts) / 12 == pytest.approx(-3.0)
    assert min(math.dist(a, b) for i, a in enumerate(pts) for b in pts[i + 1 :]) >= 4.0 - 1e-9


def test_a_target_circle_turned_half_round_sends_every_vehicle_across() -> None:
    conflict = bundled("conflict_20")
    starts = np.array([v.start for v in conflict.vehicles])
    targets = np.array([v.target for v in conflict.vehicles])
    np.testing.assert_allclose(targets, -starts, atol=1e-9)  # through the centre, all at 25 m
    np.testing.assert_allclose(np.hypot(*starts.T), 25.0)
    assert starts[0] == pytest.approx((25.0, 0.0))  # the first due north (bearing 0)


FLEET = """
name = "r"
duration_s = 10.0
[environment]
size_m = [100.0, 100.0]
[agents]
max_speed = 2.0
[fleet]
count = 20
start = { layout = "random", seed = 1 }
target = { layout = "random", seed = 2, spacing_m = 8.0 }
"""


def test_a_random_layout_is_spread_seeded_and_inside() -> None:
    s = parse_scenario(FLEET)
    starts, targets = [v.start for v in s.vehicles], [v.target for v in s.vehicles]
    assert starts == [v.start for v in parse_scenario(FLEET).vehicles]  # the same points from its seed
    for points, spacing in ((starts, 5.0), (targets, 8.0)):
        assert min(math.dist(a, b) for i, a in enumerate(points) for b in points[i + 1 :]) >= spacing
        assert max(abs(c) for p in points for c in p) <= 45.0  # 5 m inside the edges
    assert starts != targets
    assert parse_scenario(FLEET.replace("seed = 2, ", "seed = 1, ")).vehicles[0].target == starts[0]


@pytest.mark.parametrize(
    "change, message",
    [
        ('{ layout = "random", seed = 1 }', None),
        ('{ layout = "random" }', "fleet.start.seed"),
        ('{ layout = "grid", seed = 1 }', 'only for layout = "random"'),
        ('{ layout = "random", seed = 1, radius_m = 3.0 }', "radius_m: unknown field"),
        ('{ layout = "random", seed = 1, spacing_m = 30.0 }', "do not fit"),
    ],
)
def test_a_random_layout_refuses_what_it_cannot_draw(change: str, message: str | None) -> None:
    text = FLEET.replace('{ layout = "random", seed = 1 }', change)
    if message is None:
        parse_scenario(text)
        return
    with pytest.raises(ScenarioError, match=message):
        parse_scenario(text)


def test_swarm_check_command(tmp_path: Path) -> None:
    ok = subprocess.run(
        [sys.executable, "-m", "harness.cli", "check", "load_dropoff"], capture_output=True, text=True, timeout=60
    )
    assert ok.returncode == 0 and "load_dropoff: 3 vehicles" in ok.stdout
    bad = tmp_path / "bad.toml"
    bad.write_text(MINIMAL + "colour = 1\n")
    out = subprocess.run(
        [sys.executable, "-m", "harness.cli", "check", str(bad)], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 2 and f"{bad}:11: vehicles[0].colour: unknown field" in out.stderr


# ------------------------------------------------------------------------- external vehicles
MIXED = (
    MINIMAL
    + """
[[vehicles]]
start = [0.0, 20.0]
target = [10.0, 20.0]
mavlink = "tcpout://127.0.0.1:5760"
system_id = 2
"""
)


def test_a_vehicle_may_name_an_autopilot_and_the_run_is_then_on_the_wall_clock() -> None:
    s = parse_scenario(MIXED)
    emulated, external = s.vehicles
    assert not emulated.external and emulated.mavlink is None
    assert external.external and external.mavlink is not None
    assert external.mavlink.url == "tcpout://127.0.0.1:5760" and external.system_id == 2
    assert s.clock == "realtime"
    assert parse_scenario(MIXED.replace("system_id = 2\n", "")).vehicles[1].system_id is None


def test_lockstep_with_an_autopilot_is_refused_before_anything_starts(tmp_path: Path) -> None:
    assert problems('clock = "lockstep"\n' + MIXED) == [
        (
            "clock",
            1,
            "lockstep needs every vehicle emulated or firmware the harness starts, and vehicles[1] is an "
            'autopilot at a URL (mavlink = ...): use clock = "realtime"',
        )
    ]
    from contracts.errors import ConfigError
    from harness.run.launch import make_plan

    with pytest.raises(ConfigError, match=r"vehicles\[1\] is an autopilot"):  # as swarm rerun asks
        make_plan(parse_scenario(MIXED), tmp_path / "s.toml", tmp_path / "r.mcap", "r", realtime=False)
    plan = make_plan(parse_scenario(MIXED), tmp_path / "s.toml", tmp_path / "r.mcap", "r")
    assert plan.realtime and plan.emulated_groups() == [(0,)]  # no process for the autopilot
    assert plan.agent_config(1).mavlink is not None and plan.agent_config(1).start is not None


@pytest.mark.parametrize(
    "entry, field, reason",
    [
        ('mavlink = "udp://0.0.0.0:14550"', "vehicles[1].mavlink", "not a MAVLink URL"),
        ('mavlink = "udpin://0.0.0.0:99999"', "vehicles[1].mavlink", "port must be 1..65535"),
        ("mavlink = 14550", "vehicles[1].mavlink", "a MAVLink URL is a string"),
        ('mavlink = "udpin://0.0.0.0:14550"\npersona = "ardupilot"', "vehicles[1].persona", "only for an emulated"),
        ('mavlink = "udpin://0.0.0.0:14550"\npayload_kg = 1.0', "vehicles[1].payload_kg", "only for an emulated"),
        ('mavlink = "udpin://0.0.0.0:14550"\nsystem_id = 255', "vehicles[1].system_id", "must be in [1, 254]"),
        ("system_id = 3", "vehicles[1].system_id", "only for an external vehicle"),
    ],
)
def test_a_bad_external_vehicle_names_its_field(entry: str, field: str, reason: str) -> None:
    text = MINIMAL + f"[[vehicles]]\nstart = [0.0, 20.0]\ntarget = [10.0, 20.0]\n{entry}\n"
    found = problems(text)
    assert [(f, r) for f, _, r in found if f == field and reason in r], found


def test_vehicles_on_one_link_need_their_own_system_ids() -> None:
    twice = (
        MIXED
        + """
[[vehicles]]
start = [0.0, 40.0]
target = [10.0, 40.0]
mavlink = "tcpout://127.0.0.1:5760"
system_id = 2
"""
    )
    found = problems(twice)
    assert [f for f, _, r in found if "share the link tcpout://127.0.0.1:5760" in r] == ["vehicles[2].system_id"]
    assert len(parse_scenario(twice.replace("system_id = 2\n", "system_id = 3\n", 1)).vehicles) == 3


def test_swarm_check_accepts_a_mixed_swarm(tmp_path: Path) -> None:
    path = tmp_path / "mixed.toml"
    path.write_text(MIXED)
    out = subprocess.run(
        [sys.executable, "-m", "harness.cli", "check", str(path)], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0, out.stderr
