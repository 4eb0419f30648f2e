"""The classic baselines (``agents.policies.baselines``): straight-line flight, ORCA and paced ORCA.

ORCA's decisions are checked bit for bit against a plain-Python ORCA in single precision (RVO2's
algorithm, the agent-agent part, each operation as RVO2 orders it): what the ``pyrvo`` wheel
computes is fixed by IEEE arithmetic alone, on any CPU.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from agents.companion.neighbours import HEARD
from agents.learning.env import EnvConfig
from agents.learning.evaluate import Case, random_case, rollout
from agents.learning.export import export_actor
from agents.learning.networks import Actor
from agents.policies.baselines import (
    SHIELD_NEIGHBOURS,
    OrcaPolicy,
    OrcaShield,
    PacedOrcaPolicy,
    StraightPolicy,
    orca_velocity,
    preferred_velocity,
)
from agents.policies.policy import ActorPolicy, load_policy, observation_slots
from agents.scenario import parse_scenario
from contracts.errors import ConfigError
from contracts.observation import Observation, observation_size, observe
from harness.recording.process_replay import compare, replay_agent
from harness.run.command import RunOptions, run_scenario

F = np.float32
EPSILON = F(0.00001)
ORCA2 = Path(__file__).parent / "scenarios" / "orca2.toml"

Real = np.floating[Any]
"""A scalar of the reference: float32 as RVO2's, or float64."""
Vec = tuple[Real, Real]
Line = tuple[Vec, Vec]
"""An ORCA half-plane's boundary: a point and a unit direction."""


# ---------------------------------------------------------------- a plain-Python ORCA (RVO2's order)
def _dot(a: Vec, b: Vec) -> Real:
    return a[0] * b[0] + a[1] * b[1]


def _det(a: Vec, b: Vec) -> Real:
    return a[0] * b[1] - a[1] * b[0]


def _mul(v: Vec, s: Real) -> Vec:
    return (v[0] * s, v[1] * s)


def _add(a: Vec, b: Vec) -> Vec:
    return (a[0] + b[0], a[1] + b[1])


def _sub(a: Vec, b: Vec) -> Vec:
    return (a[0] - b[0], a[1] - b[1])


def _div(v: Vec, s: Real) -> Vec:
    inv = F(1) / s
    return (v[0] * inv, v[1] * inv)


def _normalize(v: Vec) -> Vec:
    return _div(v, np.sqrt(_dot(v, v)))


def _lp1(lines: list[Line], no: int, radius: Real, opt: Vec, direction_opt: bool) -> Vec | None:
    point, direction = lines[no]
    dot = _dot(point, direction)
    disc = dot * dot + radius * radius - _dot(point, point)
    if disc < 0:
        return None
    root = np.sqrt(disc)
    t_left, t_right = -dot - root, -dot + root
    for i in range(no):
        denominator = _det(direction, lines[i][1])
        numerator = _det(lines[i][1], _sub(point, lines[i][0]))
        if abs(denominator) <= EPSILON:
            if numerator < 0:
                return None
            continue
        t = numerator / denominator
        if denominator >= 0:
            t_right = min(t_right, t)
        else:
            t_left = max(t_left, t)
        if t_left > t_right:
            return None
    if direction_opt:
        t = t_right if _dot(opt, direction) > 0 else t_left
    else:
        t = min(max(_dot(direction, _sub(opt, point)), t_left), t_right)
    return _add(point, _mul(direction, t))


def _lp2(lines: list[Line], radius: Real, opt: Vec, direction_opt: bool) -> tuple[int, Vec]:
    if direction_opt:
        result = _mul(opt, radius)
    elif _dot(opt, opt) > radius * radius:
        result = _mul(_normalize(opt), radius)
    else:
        result = opt
    for i, (point, direction) in enumerate(lines):
        if _det(direction, _sub(point, result)) > 0:
            moved = _lp1(lines, i, radius, opt, direction_opt)
            if moved is None:
                return i, result
            result = moved
    return len(lines), result


def _lp3(lines: list[Line], begin: int, radius: Real, result: Vec) -> Vec:
    distance = F(0)
    for i in range(begin, len(lines)):
        point, direction = lines[i]
        if _det(direction, _sub(point, result)) > distance:
            projected = []
            for j in range(i):
                determinant = _det(direction, lines[j][1])
                if abs(determinant) <= EPSILON:
                    if _dot(direction, lines[j][1]) > 0:
                        continue
                    p = _mul(_add(point, lines[j][0]), F(0.5))
                else:
                    along = _det(lines[j][1], _sub(point, lines[j][0])) / determinant
                    p = _add(point, _mul(direction, along))
                projected.append((p, _normalize(_sub(lines[j][1], direction))))
            failed, candidate = _lp2(projected, radius, (-direction[1], direction[0]), True)
            if failed >= len(projected):
                result = candidate
            distance = _det(direction, _sub(point, result))
    return result


def orca_reference(
    velocity: np.ndarray,
    preferred: np.ndarray,
    offsets: np.ndarray,
    velocities: np.ndarray,
    radius: float,
    horizon: float,
    step: float,
    max_speed: float,
    real: type[Real] = F,
) -> tuple[float, float]:
    """RVO2's new velocity of an agent at the origin, operation by operation, in ``real``
    (float32, as RVO2; float64 only to show that the comparison is sharp)."""
    v = (real(velocity[0]), real(velocity[1]))
    others = [((real(o[0]), real(o[1])), (real(w[0]), real(w[1]))) for o, w in zip(offsets, velocities)]
    others.sort(key=lambda pair: _dot(pair[0], pair[0]))  # RVO2's order: nearest first (no ties here)
    r = real(radius) + real(radius)
    r_sq = r * r
    inv_horizon, inv_step = real(1) / real(horizon), real(1) / real(step)
    lines = []
    for rel_p, other_v in others:
        rel_v = _sub(v, other_v)
        dist_sq = _dot(rel_p, rel_p)
        if dist_sq > r_sq:
            w = _sub(rel_v, _mul(rel_p, inv_horizon))
            w_sq = _dot(w, w)
            dot = _dot(w, rel_p)
            if dot < 0 and dot * dot > r_sq * w_sq:
                w_len = np.sqrt(w_sq)
                unit = _div(w, w_len)
                direction = (unit[1], -unit[0])
                u = _mul(unit, r * inv_horizon - w_len)
            else:
                leg = np.sqrt(dist_sq - r_sq)
                if _det(rel_p, w) > 0:
                    d = (rel_p[0] * leg - rel_p[1] * r, rel_p[0] * r + rel_p[1] * leg)
                    direction = _div(d, dist_sq)
                else:
                    d = (rel_p[0] * leg + rel_p[1] * r, -rel_p[0] * r + rel_p[1] * leg)
                    direction = _div(d, dist_sq)
                    direction = (-direction[0], -direction[1])
                u = _sub(_mul(direction, _dot(rel_v, direction)), rel_v)
        else:
            w = _sub(rel_v, _mul(rel_p, inv_step))
            w_len = np.sqrt(_dot(w, w))
            unit = _div(w, w_len)
            direction = (unit[1], -unit[0])
            u = _mul(unit, r * inv_step - w_len)
        lines.append((_add(v, _mul(u, F(0.5))), direction))
    speed = real(max_speed)
    pref = (real(preferred[0]), real(preferred[1]))
    failed, result = _lp2(lines, speed, pref, False)
    if failed < len(lines):
        result = _lp3(lines, failed, speed, result)
    return float(result[0]), float(result[1])


# ---------------------------------------------------------------- ORCA, bit for bit
def _random_agent(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    m = int(rng.integers(0, 5))
    spread = rng.choice([2.0, 6.0, 30.0])  # overlapping (the collision branch) to far apart
    offsets = rng.uniform(-spread, spread, (m, 2))
    return rng.uniform(-8, 8, 2), rng.uniform(-12, 12, 2), offsets, rng.uniform(-8, 8, (m, 2)), rng.uniform(1, 12)


def test_orca_is_rvo2s_algorithm_in_single_precision_bit_for_bit() -> None:
    rng = np.random.default_rng(11)
    policy = OrcaPolicy(max_speed=1.0)
    branches = {"lp3": 0, "overlap": 0}
    for _ in range(3000):
        velocity, preferred, offsets, velocities, vmax = _random_agent(rng)
        got = policy.velocity(velocity, preferred, offsets, velocities, vmax)
        want = orca_reference(velocity, preferred, offsets, velocities, 1.5, 5.0, 0.1, vmax)
        assert got == want, (velocity, preferred, offsets, velocities, vmax)
        branches["overlap"] += int(any(math.hypot(*o) <= 3.0 for o in offsets))
        branches["lp3"] += int(math.hypot(*got) < vmax * 0.999 and math.hypot(*preferred) > vmax)
    assert min(branches.values()) > 50, branches  # the cases reached every branch


def test_orca_with_any_radius_and_horizon_is_rvo2s_algorithm_bit_for_bit() -> None:
    """Paced ORCA's radii (growing with the speed) and horizon go through the same arithmetic."""
    rng = np.random.default_rng(13)
    for _ in range(1000):
        velocity, preferred, offsets, velocities, vmax = _random_agent(rng)
        radius, horizon = float(rng.uniform(1.5, 3.5)), float(rng.choice([3.0, 5.0]))
        got = orca_velocity(velocity, preferred, offsets, velocities, vmax, radius, horizon, 0.1)
        want = orca_reference(velocity, preferred, offsets, velocities, radius, horizon, 0.1, vmax)
        assert got == want, (velocity, preferred, offsets, velocities, vmax, radius, horizon)


def test_the_comparison_is_sharp() -> None:
    """The same algorithm in double precision differs in the last bits nearly always."""
    rng = np.random.default_rng(12)
    policy = OrcaPolicy(max_speed=1.0)
    differ = 0
    for _ in range(200):
        velocity, preferred, offsets, velocities, vmax = _random_agent(rng)
        got = policy.velocity(velocity, preferred, offsets, velocities, vmax)
        in_double = orca_reference(velocity, preferred, offsets, velocities, 1.5, 5.0, 0.1, vmax, real=np.float64)
        differ += got != in_double
    assert differ > 150


# ---------------------------------------------------------------- the policies
def _obs(
    position: tuple[float, float],
    velocity: tuple[float, float],
    target: tuple[float, float],
    others: list[tuple[float, float]],
    others_velocity: list[tuple[float, float]],
    k: int = 2,
) -> Observation:
    n = len(others)
    return observe(
        np.array([position], float),
        np.array([velocity], float),
        np.array([target], float),
        np.array([others], float).reshape(1, n, 2),
        np.array([others_velocity], float).reshape(1, n, 2),
        np.zeros((1, n)),
        np.ones((1, n), bool),
        k,
        50.0,
    )


def test_straight_flies_at_full_speed_and_slows_only_to_stop_at_the_target() -> None:
    far = _obs((0, 0), (0, 0), (30, 40), [(1.0, 1.0)], [(0, 0)])
    assert np.allclose(StraightPolicy(4.0).act(far), [[2.4, 3.2]])  # a neighbour in the way changes nothing
    near = _obs((0, 0), (0, 0), (3, 4), [], [])
    assert np.allclose(StraightPolicy(4.0).act(near), [[1.5, 2.0]])  # 0.5 /s x 5 m


def test_orca_flies_straight_when_no_one_is_near_and_swerves_when_someone_comes() -> None:
    alone = _obs((0, 0), (4, 0), (100, 0), [], [])
    assert np.allclose(OrcaPolicy(4.0).act(alone), preferred_velocity(alone, 4.0), atol=1e-6)
    head_on = _obs((0, 0), (4, 0), (100, 0), [(12.0, 0.2)], [(-4.0, 0.0)])
    command = OrcaPolicy(4.0).act(head_on)[0]
    assert abs(command[1]) > 0.5  # sideways
    assert math.hypot(*command) <= 4.0


@pytest.mark.parametrize("spec", ["builtin:orca", "builtin:paced-orca", "builtin:straight"])
def test_the_baselines_are_built_in_policies(spec: str) -> None:

    policy = load_policy(spec, np.array([3.0, 5.0]))
    obs = observe(
        np.zeros((2, 2)), np.zeros((2, 2)), np.array([[50.0, 0], [0, 50.0]]),
        np.zeros((2, 0, 2)), np.zeros((2, 0, 2)), np.zeros((2, 0)), np.zeros((2, 0), bool), 2, 50.0,
    )  # fmt: skip
    assert np.allclose(np.hypot(*policy.act(obs).T), [3.0, 5.0])


def _crossing_case(episodes: int) -> Case:
    """Four agents whose straight paths all meet at the centre at the same time."""
    angles = np.arange(4) * np.pi / 2 + 0.1
    way = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    env = EnvConfig(agents=4, envs=episodes, size_m=(80.0, 80.0), max_speed=4.0, max_steps=600)
    return Case("crossing 4", env, -25.0 * way, 25.0 * way, jitter_m=1.0)


def test_orca_crosses_where_straight_flight_collides() -> None:
    orca = rollout(_crossing_case(8), lambda obs, speeds: OrcaPolicy(speeds).act(obs))
    straight = rollout(_crossing_case(8), lambda obs, speeds: StraightPolicy(speeds).act(obs))
    assert straight["collision_rate"] == 1.0
    assert orca["collision_rate"] == 0.0
    assert orca["success_rate"] >= 0.75  # ORCA may deadlock in a symmetric crossing: 1 of these 8 does


def _fly(policy: type, agents: int, speed: float, episodes: int) -> dict:
    return rollout(random_case(agents, speed, episodes), lambda obs, speeds: policy(speeds).act(obs), seed=5)


def test_paced_orca_arrives_closer_together_than_orca() -> None:
    orca, paced = _fly(OrcaPolicy, 6, 4.0, 8), _fly(PacedOrcaPolicy, 6, 4.0, 8)
    assert orca["success_rate"] == paced["success_rate"] == 1.0
    assert paced["arrival_spread_s"] < 0.8 * orca["arrival_spread_s"]


def test_paced_orca_keeps_clear_at_12_mps_where_orcas_radius_is_too_small() -> None:
    """The vehicles lag behind their references at 12 m/s: ORCA's 1.5 m radius lets pairs collide."""
    orca, paced = _fly(OrcaPolicy, 10, 12.0, 12), _fly(PacedOrcaPolicy, 10, 12.0, 12)
    assert orca["collisions"] > 0
    assert paced["collisions"] == 0 and paced["worst_separation_m"] > 2.0


def test_an_actor_files_shield_and_paced_fields_are_read_back_and_anything_else_refused(tmp_path: Path) -> None:
    shield = OrcaShield(radius_m=2.0, lag_s=0.2)
    assert OrcaShield.from_spec(json.loads(json.dumps(shield.as_spec()))) == shield
    good = shield.as_spec()
    for bad, why in (
        ("orca", "unknown shield"),
        ({**good, "method": "cbf"}, "unknown shield"),
        ({k: v for k, v in good.items() if k != "lag_s"}, "expected the fields"),
        ({**good, "extra": 1.0}, "expected the fields"),
        ({**good, "radius_m": float("nan")}, "radius_m = nan"),
        ({**good, "time_horizon_s": 1e9}, "time_horizon_s"),
        ({**good, "lag_s": True}, "lag_s = True"),
        ({**good, "period_s": "0.1"}, "period_s"),
    ):
        with pytest.raises(ConfigError, match=why):
            OrcaShield.from_spec(bad)
    path = tmp_path / "actor.npz"
    export_actor(Actor(observation_size(2)), path, shield=shield)
    assert load_policy(str(path), 4.0).shield == shield  # type: ignore[attr-defined]
    with np.load(path) as f:
        arrays = {k: f[k] for k in f.files}
    spec = json.loads(str(arrays["spec"]))
    spec["shield"]["radius_m"] = -1.0
    np.savez(tmp_path / "bad.npz", **{**arrays, "spec": np.array(json.dumps(spec))})
    with pytest.raises(ConfigError, match="bad.npz.*radius_m = -1.0"):
        load_policy(str(tmp_path / "bad.npz"), 4.0)
    spec["shield"]["radius_m"], spec["observation"]["paced"] = 1.5, "yes"
    np.savez(tmp_path / "bad.npz", **{**arrays, "spec": np.array(json.dumps(spec))})
    with pytest.raises(ConfigError, match="paced = 'yes'"):
        load_policy(str(tmp_path / "bad.npz"), 4.0)
    spec["observation"]["paced"] = True  # the layout stored is the plain one
    np.savez(tmp_path / "bad.npz", **{**arrays, "spec": np.array(json.dumps(spec))})
    with pytest.raises(ConfigError, match="layout differs"):
        load_policy(str(tmp_path / "bad.npz"), 4.0)


def test_the_shield_avoids_a_neighbour_the_network_does_not_observe() -> None:
    """Two neighbours abreast are the nearest (the network's k = 2); a third, farther, comes head
    on. The shield that considers all it is given swerves; one that considers the network's two
    flies on into the third."""
    side, ahead = [(5.0, 10.0), (5.0, -10.0)], [(12.0, 0.0)]
    wide = _obs((0, 0), (4, 0), (100, 0), side + ahead, [(0.0, 0.0)] * 2 + [(-4.0, 0.0)], k=8)
    wanted = np.array([[4.0, 0.0]])
    two = OrcaShield(neighbours=2).filter(wide, wanted, 4.0)[0]
    every = OrcaShield().filter(wide, wanted, 4.0)[0]
    assert OrcaShield().neighbours == SHIELD_NEIGHBOURS == HEARD  # every neighbour the radio delivers
    assert abs(two[1]) < 0.05 and abs(every[1]) > 0.5
    # the first k slots of a wider observation are the k-neighbour observation itself
    narrow = _obs((0, 0), (4, 0), (100, 0), side + ahead, [(0.0, 0.0)] * 2 + [(-4.0, 0.0)], k=2)
    for name in ("neighbour_offset", "neighbour_velocity", "neighbour_remaining", "neighbour_present"):
        np.testing.assert_array_equal(getattr(wide.nearest(2), name), getattr(narrow, name))
    np.testing.assert_array_equal(OrcaShield(neighbours=2).filter(narrow, wanted, 4.0)[0], two)
    with pytest.raises(ValueError, match="9 neighbour slots asked of an observation of 8"):
        wide.nearest(9)


def test_an_actor_files_shield_says_how_many_it_considers_and_older_files_their_networks(tmp_path: Path) -> None:
    shield = OrcaShield(neighbours=6)
    assert shield.as_spec()["neighbours"] == 6 and OrcaShield.from_spec(shield.as_spec()) == shield
    legacy = {k: v for k, v in shield.as_spec().items() if k != "neighbours"}
    assert OrcaShield.from_spec(legacy, neighbours=2) == OrcaShield(neighbours=2)
    for bad, why in (
        (legacy, "expected the fields"),  # a version-4 file must say it
        ({**shield.as_spec(), "neighbours": 2.0}, "neighbours = 2.0"),
        ({**shield.as_spec(), "neighbours": True}, "neighbours = True"),
        ({**shield.as_spec(), "neighbours": 65}, "neighbours = 65"),
        ({**shield.as_spec(), "neighbours": -1}, "neighbours = -1"),
    ):
        with pytest.raises(ConfigError, match=why):
            OrcaShield.from_spec(bad)
    path = tmp_path / "actor.npz"
    export_actor(Actor(observation_size(2)), path, shield=OrcaShield())
    actor = load_policy(str(path), 4.0)
    assert isinstance(actor, ActorPolicy) and actor.view == SHIELD_NEIGHBOURS and actor.neighbours == 2
    assert observation_slots(actor, 2) == SHIELD_NEIGHBOURS and observation_slots(OrcaPolicy(4.0), 2) == 2
    with pytest.raises(ConfigError, match="set agents.neighbours = 2"):
        observation_slots(actor, 3)
    with pytest.raises(ConfigError, match="reads 8 slots, the observation has 2"):
        actor.act(_obs((0, 0), (4, 0), (100, 0), [(12.0, 0.0)], [(-4.0, 0.0)], k=2))
    with np.load(path) as f:
        arrays = {k: f[k] for k in f.files}
    spec = json.loads(str(arrays["spec"]))
    spec["version"] = 3
    del spec["shield"]["neighbours"]
    np.savez(tmp_path / "v3.npz", **{**arrays, "spec": np.array(json.dumps(spec))})
    old = load_policy(str(tmp_path / "v3.npz"), 4.0)
    assert isinstance(old, ActorPolicy) and old.shield == OrcaShield(neighbours=2) and old.view == 2


# ---------------------------------------------------------------- in swarm run
def test_orca_flies_in_a_lockstep_run_and_its_agents_replay_exactly(tmp_path: Path) -> None:
    text = ORCA2.read_text()
    out = tmp_path / "orca2.mcap"
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        code = run_scenario(parse_scenario(text, str(ORCA2)), text, out, RunOptions(quiet=True), tmp_path / "s.json")
    summary = json.loads((tmp_path / "s.json").read_text())
    assert code == 0, summary
    assert summary["collisions"] == 0 and summary["min_separation_m"] > 2.0
    for agent in (0, 1):
        result = compare(replay_agent(out, agent), out)
        assert result.equal, result.report()


def test_swarm_evals_rows_say_what_a_shield_changed_and_fly_the_network_alone_beside_it(tmp_path: Path) -> None:
    """A shielded actor's row counts the decisions its shield changed; ``with_bare_networks``
    adds the same network without it, on the same episodes."""
    from agents import policies
    from agents.learning.evaluate import (
        ActorAct,
        Split,
        conflict_case,
        evaluate,
        format_table,
        policy_act,
        with_bare_networks,
    )

    bundled = policies.path(policies.DEFAULT)
    assert bundled is not None
    with np.load(bundled) as f:
        arrays = {k: f[k] for k in f.files}
    paths = {}
    for name, shield in (("every", OrcaShield()), ("none", OrcaShield(neighbours=0))):
        spec = {**json.loads(str(arrays["spec"])), "version": 4, "shield": shield.as_spec()}
        paths[name] = tmp_path / f"{name}.npz"  # the bundled network behind these shields
        np.savez(paths[name], **{**arrays, "spec": np.array(json.dumps(spec))})
    acts = with_bare_networks({name: policy_act(str(path)) for name, path in paths.items()})
    acts["builtin:orca"] = policy_act("builtin:orca")
    assert list(acts) == ["every", "every (no shield)", "none", "none (no shield)", "builtin:orca"]
    assert isinstance(acts["every (no shield)"], ActorAct) and not acts["every (no shield)"].shielded
    rows = evaluate(acts, Split("test", (conflict_case(6, 4.0, 2),), 5))
    by = {r["policy"]: r for r in rows}
    assert 0.0 < by["every"]["shield_changed"] <= 1.0 and by["every"]["shield_mean_change_mps"] > 0.0
    assert by["none"]["shield_changed"] == 0.0  # no neighbour considered: it only caps the speed
    assert by["every (no shield)"]["shield"] == "off" and by["every (no shield)"]["shield_changed"] is None
    assert by["none (no shield)"]["success_rate"] == by["every (no shield)"]["success_rate"]  # one network
    assert "shield" not in by["builtin:orca"]
    table = format_table(rows)
    assert "every (no shield)" in table and f"{100 * by['every']['shield_changed']:.0f}%" in table


def test_format_table_widens_the_policy_column_for_a_long_name() -> None:
    """Every line of a table keeps its columns where the header has them, however long a policy's
    name (an actor file's path, with " (no shield)" after it)."""
    from agents.learning.evaluate import POLICY_WIDTH, format_table

    row = {
        "scenario": "conflict N=6 @4 m/s",
        "agents": 6,
        "episodes": 2,
        "success_rate": 1.0,
        "success_ci": [0.2, 1.0],
        "collision_rate": 0.0,
        "collision_ci": [0.0, 0.8],
        "smoothness": 0.1,
        "collisions_per_agent_hour": 0.0,
        "collisions_per_agent_hour_ci": [0.0, 1.0],
        "mean_time_to_success_s": 20.0,
        "mean_time_to_success_ci": [19.0, 21.0],
        "arrival_spread_s": 2.0,
        "arrival_spread_ci": [1.0, 3.0],
        "min_separation_m": 3.0,
        "worst_separation_m": 2.0,
    }
    long = "runs/imitate/imitation/policy.npz (no shield)"
    assert len(long) > POLICY_WIDTH
    lines = format_table([{**row, "policy": "builtin:orca"}, {**row, "policy": long}]).splitlines()
    at = lines[0].index(" N ")
    assert {line.index(" 6 ", len("conflict N=6 @4 m/s")) for line in lines[2:]} == {at}
    assert format_table([{**row, "policy": "builtin:orca"}], len(long)).splitlines()[0] == lines[0]


def test_swarm_eval_flies_each_actor_with_the_neighbours_its_file_names(tmp_path: Path) -> None:
    """A case's agents observe 2 neighbours; an actor whose network reads 4 flies the same
    episodes observing 4 (its network alone) or its shield's view (behind it), not a refusal."""
    from agents.learning.evaluate import ActorAct, Split, evaluate, with_bare_networks

    path = tmp_path / "k4.npz"
    export_actor(Actor(observation_size(4)), path, neighbours=4, shield=OrcaShield())
    policy = load_policy(str(path), 4.0)
    assert isinstance(policy, ActorPolicy)
    acts = with_bare_networks({"k4": ActorAct(policy)})
    shielded, bare = acts["k4"], acts["k4 (no shield)"]
    assert isinstance(shielded, ActorAct) and isinstance(bare, ActorAct)
    assert shielded.slots == SHIELD_NEIGHBOURS and bare.slots == 4
    case = random_case(6, 4.0, 2)
    assert case.env.neighbours == 2
    rows = evaluate(acts, Split("test", (case,), 5))
    assert [r["policy"] for r in rows] == ["k4", "k4 (no shield)"] and rows[0]["shield"] == "on"
