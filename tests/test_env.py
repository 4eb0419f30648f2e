"""The batched navigation environment and its PettingZoo face."""

from __future__ import annotations

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from agents.learning import swarm_observation
from agents.learning.env import CONFLICT_RADIUS_M, EnvConfig, SwarmNavigation
from agents.learning.parallel import SwarmParallelEnv
from agents.policies.policy import PacePolicy
from contracts.observation import (
    NEAR_M,
    NEIGHBOUR_LAYOUT,
    OBS_LAYOUT,
    PACE_FEATURE,
    SPEED_REF_MPS,
    observation_layout,
    observation_size,
    observation_vector,
)


def test_the_parallel_env_passes_pettingzoos_api_test() -> None:
    env = SwarmParallelEnv(EnvConfig(max_steps=60))
    parallel_api_test(env, num_cycles=300)
    env.reset(seed=3)
    assert env.state().shape == env.state_space.shape
    varied = SwarmParallelEnv(EnvConfig(max_steps=60, speed_range=(1.0, 12.0)))
    assert varied.action_space("uav_0").high.tolist() == [12.0, 12.0]  # the fastest episode's range
    parallel_api_test(varied, num_cycles=100)


def line(*points: tuple[float, float]) -> np.ndarray:
    return np.array([points], dtype=float)


def test_reward_is_the_papers_eq_8() -> None:
    c = EnvConfig(agents=2, goal_radius_m=2.0)
    env = SwarmNavigation(c)
    env.reset(starts=line((0.0, 0.0), (0.0, 20.0)), targets=line((30.0, 0.0), (1.0, 20.0)))
    out = env.step(np.zeros((1, 2, 2)))
    d = np.hypot(*(env.model.position_ned[0, :, :2] - env.target[0]).T)
    assert d[0] > 25 and d[1] < 2
    np.testing.assert_allclose(out.reward[0], [-0.01 * d[0], -0.01 * d[1] + 10.0])
    assert not out.terminated[0] and not out.truncated[0]
    env.reset(starts=line((0.0, 0.0), (0.0, 20.0)), targets=line((0.5, 0.0), (1.0, 20.0)))
    out = env.step(np.zeros((1, 2, 2)))
    assert out.terminated[0] and out.in_goal.all()
    d = np.hypot(*(env.model.position_ned[0, :, :2] - env.target[0]).T)
    np.testing.assert_allclose(out.reward[0], -0.01 * d + 10.0 + 100.0)


def test_a_collision_costs_100_each_and_ends_the_episode() -> None:
    env = SwarmNavigation(EnvConfig(agents=3))
    env.reset(starts=line((0.0, 0.0), (0.0, 0.6), (30.0, 0.0)), targets=line((40.0, 0.0), (40.0, 5.0), (-40.0, 0.0)))
    out = env.step(np.zeros((1, 3, 2)))
    assert out.collided[0].tolist() == [True, True, False] and out.terminated[0]
    assert out.reward[0, 0] < -100 and out.reward[0, 2] > -1


def test_actions_that_would_leave_the_environment_are_ignored() -> None:
    env = SwarmNavigation(EnvConfig(agents=1, size_m=(20.0, 20.0), max_speed=5.0))
    env.reset(starts=line((9.8, 0.0)), targets=line((0.0, 0.0)))
    for _ in range(20):
        env.step(np.array([[[5.0, 0.0]]]))  # north, out of the 20 m square
    assert abs(env.model.position_ned[0, 0, 0]) <= 10.0
    env.step(np.array([[[-50.0, 0.0]]]))  # inside, and limited to the maximum speed
    assert env.model.velocity_ned[0, 0, 0] < 0


def test_environments_of_a_batch_are_independent_bit_for_bit() -> None:
    starts, targets = line((0.0, 0.0), (0.0, 10.0), (5.0, 5.0)), line((20.0, 0.0), (20.0, 10.0), (25.0, 5.0))
    one = SwarmNavigation(EnvConfig(envs=1))
    many = SwarmNavigation(EnvConfig(envs=4))
    one.reset(starts=starts, targets=targets)
    many.reset(starts=np.repeat(starts, 4, 0), targets=np.repeat(targets, 4, 0))
    rng = np.random.default_rng(1)
    for _ in range(30):
        a = rng.uniform(-1, 1, (1, 3, 2))
        o1, o4 = one.step(a), many.step(np.repeat(a, 4, 0))
        for e in range(4):
            np.testing.assert_array_equal(o1.obs[0], o4.obs[e])
            np.testing.assert_array_equal(o1.reward[0], o4.reward[e])


def test_the_pace_controller_brings_a_swarm_home_through_the_shared_observation() -> None:
    c = EnvConfig(agents=3, max_speed=3.0, max_steps=400)
    env = SwarmNavigation(c, seed=2)
    env.reset(
        starts=line((-20.0, -10.0), (-20.0, 0.0), (-30.0, 10.0)), targets=line((20.0, -10.0), (20.0, 0.0), (20.0, 10.0))
    )
    policy = PacePolicy(c.max_speed)
    out = env.step(np.zeros((1, 3, 2)))
    while not (out.terminated[0] or out.truncated[0]):
        out = env.step(policy.act(env.observation()).reshape(1, 3, 2))
    assert out.in_goal.all() and not out.collided.any(), f"no swarm goal after {env.t[0]} steps"
    assert 15 < env.t[0] * c.period_s < 40  # 50 m at 3 m/s, paced to arrive together


@pytest.mark.parametrize("parallel", [False, True])
def test_the_environments_observations_are_observe_then_observation_vector(
    monkeypatch: pytest.MonkeyPatch, parallel: bool
) -> None:
    """``observations`` (one compiled pass, serial or on every core) equals what an agent
    process computes: ``observation_vector(observe(...))``, bit for bit."""
    monkeypatch.setattr(swarm_observation, "PARALLEL_ROWS", 0 if parallel else 10**9)
    env = SwarmNavigation(EnvConfig(agents=5, envs=40, speed_range=(1.0, 12.0), observation_range_m=30.0), seed=2)
    env.reset()
    rng = np.random.default_rng(0)
    for _ in range(20):
        out = env.step(rng.uniform(-12, 12, (40, 5, 2)))
        expected = observation_vector(env.observation(), np.repeat(env.max_speed, 5), 30.0)
        assert np.array_equal(out.obs.reshape(200, -1), expected)


@pytest.mark.parametrize("parallel", [False, True])
def test_the_paced_layout_adds_each_neighbours_pace_to_the_same_columns(
    monkeypatch: pytest.MonkeyPatch, parallel: bool
) -> None:
    """``paced``: after each slot's columns, own distance to go / max(own, the neighbour's), 0 in
    an empty slot; the other columns are the plain layout's, bit for bit; the batched pass equals
    the agent's."""
    monkeypatch.setattr(swarm_observation, "PARALLEL_ROWS", 0 if parallel else 10**9)
    env = SwarmNavigation(EnvConfig(agents=4, envs=30, speed_range=(1.0, 12.0), observation_range_m=40.0), seed=3)
    env.reset()
    rng = np.random.default_rng(1)
    for _ in range(10):
        env.step(rng.uniform(-12, 12, (30, 4, 2)))
    obs, speeds = env.observation(), np.repeat(env.max_speed, 4)
    plain, paced = observation_vector(obs, speeds, 40.0), observation_vector(obs, speeds, 40.0, paced=True)
    assert paced.shape == (120, observation_size(2, paced=True)) == (120, 7 + 7 * 2)
    assert observation_layout(2, paced=True)[7 + 6] == "neighbour0_" + PACE_FEATURE
    own, slot = len(OBS_LAYOUT), len(NEIGHBOUR_LAYOUT)
    keep = [c for c in range(paced.shape[1]) if c < own or (c - own) % (slot + 1) != slot]
    assert np.array_equal(paced[:, keep], plain)
    for row in range(120):
        d = obs.remaining[row]  # the portable hypot, as the feature computes it
        for j in range(2):
            other = obs.neighbour_remaining[row, j]
            want = d / max(d, other) if obs.neighbour_present[row, j] else 0.0
            assert paced[row, own + j * (slot + 1) + slot] == want
    assert 0 < np.sum(~obs.neighbour_present) < 240 and np.any(paced[:, own + slot] < 1.0)  # both kinds seen
    assert np.array_equal(env.observations(paced=True).reshape(120, -1), paced)


def test_observation_vectors_saturate_far_targets_and_scale_speeds() -> None:
    env = SwarmNavigation(EnvConfig(agents=2, max_speed=2.0, observation_range_m=50.0))
    env.reset(starts=line((0.0, 0.0), (0.0, 4.0)), targets=line((100.0, 0.0), (0.0, 9.0)))
    vec = observation_vector(env.observation(), 2.0, 50.0).reshape(2, -1)
    assert vec.shape == (2, observation_size(2)) == (2, 7 + 6 * 2)
    own, slot = len(OBS_LAYOUT), len(NEIGHBOUR_LAYOUT)
    np.testing.assert_allclose(vec[0, :4], [1.0, 0.0, 1.0, 0.0])  # 100 m away: direction only, far and near
    np.testing.assert_allclose(vec[1, :4], [0.0, 5.0 / 20.0, 0.0, 5.0 / NEAR_M])  # far: 2 m/s x 10 s
    np.testing.assert_allclose(vec[:, 4:6], 0.0)  # hovering
    np.testing.assert_allclose(vec[:, 6], 2.0 / SPEED_REF_MPS)
    np.testing.assert_allclose(vec[0, own : own + 4], [0.0, 4.0 / 50.0, 0.0, 4.0 / NEAR_M])  # the neighbour
    np.testing.assert_array_equal(vec[0, own + slot :], 0.0)  # the empty second slot
    with pytest.raises(ValueError):
        EnvConfig(agents=0)


@pytest.mark.parametrize("agents", [2, 6, 24, 40])
def test_conflict_episodes_meet_at_one_point_at_the_same_time(agents: int) -> None:
    """Every start on one circle, every target opposite: straight paths of equal length through
    the centre, so at equal speeds everyone is there at once; neighbours on the circle are
    ``min_start_separation_m`` apart however many there are, and all lies inside the area."""
    side = 100.0 if agents <= 24 else 160.0
    c = EnvConfig(agents=agents, envs=6, size_m=(side, side), conflict_fraction=1.0)
    env = SwarmNavigation(c, seed=3)
    env.reset()
    starts, targets = env.model.position_ned[..., :2], env.target
    centre = (starts + targets) / 2
    np.testing.assert_allclose(centre, np.broadcast_to(centre[:, :1], centre.shape), atol=1e-9)
    radius = np.hypot(*(starts - centre).transpose(2, 0, 1))
    np.testing.assert_allclose(radius, np.broadcast_to(radius[:, :1], radius.shape), rtol=1e-12)
    assert np.all(radius >= CONFLICT_RADIUS_M[0] - 1e-9)
    gaps = np.hypot(*(starts[:, :, None] - starts[:, None]).transpose(3, 0, 1, 2)) + np.eye(agents) * 1e9
    assert gaps.min() >= c.min_start_separation_m - 1e-9
    assert np.all(np.abs(np.concatenate([starts, targets])) <= side / 2 - c.goal_radius_m + 1e-9)
    with pytest.raises(ValueError, match="is too small"):
        SwarmNavigation(EnvConfig(agents=80, envs=1, conflict_fraction=1.0)).reset()
