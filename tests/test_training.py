"""The trainer, its learners, the exported actor and evaluation (issue 4)."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pytest
import torch

from agents.learning.env import STATE_FEATURES, STATE_LAYOUT, EnvConfig, Step, SwarmNavigation
from agents.learning.evaluate import format_table, random_case, rollout
from agents.learning.export import export_actor
from agents.learning.learners import MADDPG, CentralDDPG, LearnerConfig, agent_views
from agents.learning.networks import Actor, Critic
from agents.learning.replay import NStep
from agents.learning.symmetry import D4, Frames, vector_layout
from agents.learning.train import Trainer
from agents.learning.train_config import VALIDATION_CASES, VALIDATION_SEED, Stage, TrainConfig
from agents.policies import BASELINES
from agents.policies.policy import ActorPolicy, load_policy
from contracts.errors import ConfigError
from contracts.observation import observation_layout, observation_size, observe
from harness.scenarios.evaluation import scenario_case

OBS = observation_size(2)
"""An actor's input with k = 2 neighbours."""


def line(*points: tuple[float, float]) -> np.ndarray:
    return np.array([points], dtype=float)


def test_the_networks_have_the_papers_shape() -> None:
    actor, critic = Actor(OBS), Critic(36, 6)
    assert sum(isinstance(m, torch.nn.Linear) for m in actor.modules()) == 5  # 4 hidden + output
    assert len(critic.state_path) == 14 and len(critic.action_path) == 2 and len(critic.joint) == 4
    out = actor(torch.randn(7, OBS))
    assert out.shape == (7, 2) and out.abs().max() <= 1
    assert critic(torch.randn(7, 36), torch.randn(7, 6)).shape == (1, 7)


def test_twin_critics_are_two_independent_critics_evaluated_together() -> None:
    torch.manual_seed(0)
    twin, single = Critic(36, 6, hidden=16, members=2), Critic(36, 6, hidden=16)
    state, action = torch.randn(5, 36), torch.randn(5, 6)
    both = twin(state, action)
    assert both.shape == (2, 5) and not torch.allclose(both[0], both[1])
    for k in range(2):
        single.load_state_dict({name: w[k : k + 1] for name, w in twin.state_dict().items()})
        torch.testing.assert_close(single(state, action)[0], both[k])


def test_numpy_and_torch_actors_agree_to_1e_5(tmp_path: Path) -> None:
    torch.manual_seed(0)
    actor = Actor(OBS)
    path = tmp_path / "actor.npz"
    export_actor(actor, path, trained={"seed": 0})
    env = SwarmNavigation(EnvConfig(agents=3, envs=64, max_speed=5.0), seed=4)
    env.reset()
    for _ in range(5):
        env.step(np.random.default_rng(0).uniform(-5, 5, (64, 3, 2)))
    policy = ActorPolicy(path, max_speed=5.0)
    vec = policy.vector(env.observation())
    np.testing.assert_allclose(vec, env.observations().reshape(-1, vec.shape[1]), rtol=0, atol=1e-12)
    with torch.no_grad():
        reference = actor(torch.as_tensor(vec, dtype=torch.float32)).numpy() * 5.0
    np.testing.assert_allclose(policy.act(env.observation()), reference, atol=1e-5)
    assert policy.spec["trained"] == {"seed": 0} and policy.spec["observation"]["neighbours"] == 2


def test_the_agent_loader_runs_exported_files_and_refuses_others(tmp_path: Path) -> None:
    path = tmp_path / "actor.npz"
    export_actor(Actor(OBS), path)
    policy = load_policy(str(path), 3.0)
    obs = observe(
        np.zeros((1, 2)),
        np.zeros((1, 2)),
        np.array([[30.0, 0.0]]),
        np.zeros((1, 1, 2)),
        np.zeros((1, 1, 2)),
        np.zeros((1, 1)),
        np.zeros((1, 1), dtype=bool),
        2,
        50.0,
    )
    assert policy.act(obs).shape == (1, 2) and np.hypot(*policy.act(obs)[0]) <= 3.0 * np.sqrt(2)
    bad = tmp_path / "bad.npz"
    np.savez(bad, w0=np.zeros(3))
    with pytest.raises(ConfigError, match="not an exported actor"):
        load_policy(str(bad), 3.0)
    three = observe(
        np.zeros((1, 2)),
        np.zeros((1, 2)),
        np.array([[30.0, 0.0]]),
        np.zeros((1, 3, 2)),
        np.zeros((1, 3, 2)),
        np.zeros((1, 3)),
        np.ones((1, 3), dtype=bool),
        3,
        50.0,
    )
    with pytest.raises(ConfigError, match="neighbours"):
        policy.act(three)


def test_difference_rewards_credit_each_agent_with_its_effect_on_the_others() -> None:
    starts = line((0.0, 0.0), (0.0, 0.5), (30.0, 0.0))
    targets = line((40.0, 0.0), (40.0, 5.0), (30.5, 0.0))
    local = SwarmNavigation(EnvConfig(agents=3))
    diff = SwarmNavigation(EnvConfig(agents=3, credit="difference"))
    team = SwarmNavigation(EnvConfig(agents=3, credit="team"))
    for env in (local, diff, team):
        env.reset(starts=starts, targets=targets)
    outs = [env.step(np.zeros((1, 3, 2))) for env in (local, diff, team)]
    r_local, r_diff, r_team = (o.reward[0] for o in outs)
    # 0 and 1 collide with each other: without either, the other would not have collided.
    np.testing.assert_allclose(r_diff[:2], r_local[:2] - 100.0)
    np.testing.assert_allclose(r_diff[2], r_local[2])
    np.testing.assert_allclose(r_team, r_local.sum())


def test_difference_rewards_count_the_swarm_bonus_an_agent_completes() -> None:
    env = SwarmNavigation(EnvConfig(agents=2, credit="difference"))
    env.reset(starts=line((0.0, 0.0), (0.0, 20.0)), targets=line((0.5, 0.0), (30.0, 20.0)))
    out = env.step(np.zeros((1, 2, 2)))
    local = -0.01 * out.distance[0] + 10.0 * out.in_goal[0]
    # Agent 0 is in: without agent 1, agent 0 alone would have the swarm bonus, so agent 1 costs it.
    np.testing.assert_allclose(out.reward[0], local + [0.0, -100.0])


def test_one_dimensional_targets_lie_due_north_or_south_and_speeds_vary_per_episode() -> None:
    env = SwarmNavigation(EnvConfig(agents=3, envs=50, dims=1, speed_range=(1.0, 12.0)), seed=3)
    env.reset()
    start = env.model.position_ned[..., :2]
    np.testing.assert_allclose(env.target[..., 1], start[..., 1])
    assert env.max_speed.min() >= 1.0 and env.max_speed.max() <= 12.0 and np.ptp(env.max_speed) > 5
    assert env.state().shape == (50, 3 * STATE_FEATURES)


def _meeting_residual(starts: np.ndarray, targets: np.ndarray) -> float:
    """How far (m) the agents are from all reaching one point after the same distance along
    their start -> target lines: least squares over the point and the distance."""
    way = targets - starts
    way /= np.linalg.norm(way, axis=-1, keepdims=True)
    n = len(starts)
    a = np.zeros((2 * n, 3))
    a[:, :2] = np.tile(np.eye(2), (n, 1))
    a[:, 2] = -way.reshape(-1)
    _, residual, *_ = np.linalg.lstsq(a, starts.reshape(-1), rcond=None)
    return float(np.sqrt(residual.sum()))


def test_crossing_episodes_bring_every_agent_to_one_point_at_once() -> None:
    env = SwarmNavigation(EnvConfig(agents=3, envs=40, crossing_fraction=0.5), seed=3)
    env.reset()
    starts = env.model.position_ned[..., :2]
    residual = np.array([_meeting_residual(starts[e], env.target[e]) for e in range(40)])
    crossing = residual < 1e-9
    assert 10 <= crossing.sum() <= 30
    assert residual[~crossing].min() > 0.1  # independent random points do not line up
    for points in (starts, env.target):
        gap = np.linalg.norm(points[:, :, None] - points[:, None], axis=-1)[:, *np.triu_indices(3, 1)]
        assert gap.min() >= env.config.min_start_separation_m
    assert np.abs(np.concatenate([starts, env.target])).max() <= 50.0


def _is_grid(points: np.ndarray, spacing: tuple[float, float]) -> bool:
    """Every point's nearest neighbour at one distance within ``spacing`` (a grid or a line)."""
    gap = np.linalg.norm(points[:, None] - points[None], axis=-1) + np.diag(np.full(len(points), np.inf))
    nearest = gap.min(axis=1)
    return bool(np.ptp(nearest) < 1e-9 and spacing[0] - 1e-9 <= nearest[0] <= spacing[1] + 1e-9)


def test_packed_episodes_end_in_a_tight_formation_inside_the_area() -> None:
    env = SwarmNavigation(EnvConfig(agents=10, envs=60, size_m=(180.0, 180.0), packed_fraction=0.5), seed=4)
    env.reset()
    starts = env.model.position_ned[..., :2]
    spacing = (5.0, 7.0)  # FORMATION_SPACING x min_start_separation_m
    packed = np.array([_is_grid(env.target[e], spacing) for e in range(60)])
    assert 18 <= packed.sum() <= 42
    packed_starts = np.array([_is_grid(starts[e], spacing) for e in range(60)])
    assert not packed_starts[~packed].any() and 0 < packed_starts[packed].sum() < packed.sum()  # in about half
    assert np.abs(np.concatenate([starts, env.target])).max() <= 90.0 - 2.0  # inside, off the edge by the goal
    with pytest.raises(ValueError, match="together at most 1"):
        EnvConfig(crossing_fraction=0.6, packed_fraction=0.5)


def test_a_crossing_that_cannot_fit_is_refused_not_drawn_forever() -> None:
    env = SwarmNavigation(EnvConfig(agents=20, envs=1, crossing_fraction=1.0), seed=3)
    with pytest.raises(ValueError, match="no crossing episode of 20 agents"):
        env.reset()


def test_resetting_some_environments_leaves_the_others_observations_alone() -> None:
    env = SwarmNavigation(EnvConfig(agents=3, envs=2), seed=1)
    env.reset()
    out = env.step(np.ones((2, 3, 2)))
    again = env.reset(mask=np.array([True, False]))
    np.testing.assert_array_equal(again[1], out.obs[1])


def _batch(b: int) -> dict[str, torch.Tensor]:
    return {
        "obs": torch.randn(b, 3, 12),
        "next_obs": torch.randn(b, 3, 12),
        "state": torch.randn(b, 3, 12),
        "next_state": torch.randn(b, 3, 12),
        "action": torch.rand(b, 3, 2) * 2 - 1,
        "reward": torch.ones(b, 3),
        "discount": torch.zeros(b),
    }


def _learner_config(critics: int = 1, policy_delay: int = 1) -> LearnerConfig:
    return LearnerConfig(
        agents=3,
        obs_dim=12,
        state_dim=STATE_FEATURES,
        hidden=32,
        tau=0.01,
        actor_lr=1e-3,
        critic_lr=1e-3,
        grad_clip=10.0,
        target_noise=0.0,
        preactivation_penalty=0.01,
        critics=critics,
        policy_delay=policy_delay,
    )


@pytest.mark.parametrize(
    "learner, critics, delay", [(MADDPG, 1, 1), (CentralDDPG, 1, 1), (MADDPG, 2, 2), (CentralDDPG, 2, 2)]
)
def test_an_update_moves_the_critic_towards_its_targets(learner: type[MADDPG], critics: int, delay: int) -> None:
    torch.manual_seed(0)
    lrn = learner(_learner_config(critics, delay))
    b = 64
    batch = _batch(b)
    first = lrn.update(batch)["loss/critic"]
    for _ in range(200):
        last = lrn.update(batch)["loss/critic"]
    assert last < 0.1 * first
    assert lrn.act(batch["obs"], batch["state"]).shape == (b, 3, 2)


def test_a_policy_delay_moves_the_actor_and_the_targets_every_few_critic_updates() -> None:
    torch.manual_seed(0)
    lrn = MADDPG(_learner_config(critics=2, policy_delay=3))
    batch = _batch(32)

    def snapshot() -> list[torch.Tensor]:
        return [p.detach().clone() for m in (lrn.actor, lrn.actor_target, lrn.critic_target) for p in m.parameters()]

    before = snapshot()
    for _ in range(2):
        lrn.update(batch)
    assert all(torch.equal(a, b) for a, b in zip(before, snapshot()))
    lrn.update(batch)
    assert all(not torch.equal(a, b) for a, b in zip(before, snapshot()))


def test_twin_critics_bootstrap_from_the_smaller_target_value() -> None:
    torch.manual_seed(0)
    lrn = MADDPG(_learner_config(critics=2))
    with torch.no_grad():  # constant critics: targets say 5 and 2, the critics 1 and 3
        for net, values in ((lrn.critic_target, (5.0, 2.0)), (lrn.critic, (1.0, 3.0))):
            net.head.weight.zero_()
            net.head.bias.copy_(torch.tensor(values)[:, None, None])
    batch = _batch(16)
    batch["discount"] = torch.ones(16)
    batch["reward"] = torch.zeros(16, 3)
    # Each critic against min(5, 2) = 2: (1 - 2)^2 + (3 - 2)^2.
    assert lrn.update(batch)["loss/critic"] == pytest.approx(2.0)


def test_n_step_transitions_sum_rewards_and_stop_at_episode_ends() -> None:
    gamma, n, e, steps = 0.9, 3, 3, 12
    rng = np.random.default_rng(0)
    reward = rng.normal(size=(steps, e, 2))
    terminated = np.zeros((steps, e), dtype=bool)
    truncated = np.zeros((steps, e), dtype=bool)
    terminated[4, 0] = terminated[5, 1] = True
    truncated[7, 0] = truncated[6, 2] = True
    ended = terminated | truncated
    ids = np.arange(steps * e, dtype=float).reshape(steps, e)  # obs of step t in env j, unique
    acc, got = NStep(n, gamma), {}
    for t in range(steps):
        out = acc.push(
            obs=ids[t],
            state=ids[t],
            action=ids[t],
            reward=reward[t],
            next_obs=ids[t] + 0.5,
            next_state=ids[t] + 0.5,
            terminated=terminated[t],
            ended=ended[t],
        )
        for i, o in enumerate(out.get("obs", [])):
            got[o] = (out["reward"][i], out["next_obs"][i], out["discount"][i])
    expected = {}
    for j in range(e):
        for t in range(steps):
            ret, m = np.zeros(2), 0
            while m < n and t + m < steps:
                ret += gamma**m * reward[t + m, j]
                m += 1
                if ended[t + m - 1, j]:
                    break
            if m == n or ended[t + m - 1, j]:
                last = t + m - 1
                expected[ids[t, j]] = (ret, ids[last, j] + 0.5, 0.0 if terminated[last, j] else gamma**m)
    assert sorted(got) == sorted(expected)
    for key, (ret, nxt, disc) in expected.items():
        np.testing.assert_allclose(got[key][0], ret)
        assert got[key][1] == nxt and np.isclose(got[key][2], disc)


@pytest.mark.parametrize("element", range(8))
def test_the_square_s_rotations_and_reflections_map_flights_onto_flights(element: int) -> None:
    """What ``symmetry`` augmentation relies on: fly a random episode and its image under a D4
    element; every observation, state and action of one is the image of the other's."""
    frames = Frames(obs=observation_layout(2), state=STATE_LAYOUT, action=vector_layout("action", 1))
    m = D4[element].double()
    rng = np.random.default_rng(element)
    config = EnvConfig(agents=3, envs=4, max_speed=6.0, size_m=(40.0, 40.0))
    a, b = SwarmNavigation(config, seed=1), SwarmNavigation(config, seed=1)
    starts, targets = rng.uniform(-18, 18, (2, 4, 3, 2))
    turn = lambda x: np.einsum("ij,...j->...i", m.numpy(), x)  # noqa: E731
    obs_a, obs_b = a.reset(starts=starts, targets=targets), b.reset(starts=turn(starts), targets=turn(targets))
    for _ in range(40):  # some of these leave the 40 m square: ignored in both
        image = lambda x, layout: frames.apply(torch.as_tensor(x)[None], layout, m[None])[0].numpy()  # noqa: E731
        np.testing.assert_allclose(obs_b, image(obs_a, "obs"), atol=1e-9)
        np.testing.assert_allclose(b.state(), image(a.state().reshape(4, 3, -1), "state").reshape(4, -1), atol=1e-9)
        action = rng.uniform(-6, 6, (4, 3, 2))
        obs_a, obs_b = a.step(action).obs, b.step(image(action, "action")).obs


def test_agent_views_put_each_agent_first() -> None:
    assert agent_views(3).tolist() == [[0, 1, 2], [1, 0, 2], [2, 0, 1]]


def tiny_config(tmp_path: Path, **kw: Any) -> TrainConfig:
    kw.setdefault("curriculum", True)
    return TrainConfig(
        out_dir=str(tmp_path),
        name="tiny",
        envs=4,
        hidden=16,
        batch_size=32,
        learning_starts=64,
        buffer_size=5_000,
        eval_every=400,
        eval_episodes=2,
        episode_steps=40,
        size_m=40.0,
        speed_range=(4.0, 12.0),
        stages=(Stage(50.0, 1, 400), Stage(2.0, 2, 400)),
        **kw,
    )


def test_training_writes_logs_checkpoints_curve_and_an_exported_actor_and_resumes(tmp_path: Path) -> None:
    config = tiny_config(tmp_path)
    trainer = Trainer(config, progress_bar=False)
    trainer.plan = (replace(trainer.plan[0], max_env_steps=400), replace(trainer.plan[1], max_env_steps=400))
    policy = trainer.run()
    out = tmp_path / "tiny"
    for name in ("metrics.csv", "checkpoint.pt", "replay.npz", "curve.png", "config.json", "policy.npz"):
        assert (out / name).exists(), name
    rows = (out / "metrics.csv").read_text().splitlines()
    assert rows[0].startswith("charts/transitions") and len(rows) >= 3
    assert ActorPolicy(policy, 4.0).spec["trained"]["seed"] == config.seed
    done = trainer.p.transitions
    longer = Trainer(
        replace(config, stages=(Stage(50.0, 1, 400), Stage(2.0, 2, 1200))), resume=True, progress_bar=False
    )
    assert longer.p.transitions == done and longer.buffer.size == trainer.buffer.size
    longer.p.done = False
    longer.run()
    assert longer.p.transitions > done


def test_the_goal_bonus_makes_completing_worth_at_least_waiting_in_the_goal(tmp_path: Path) -> None:
    trainer = Trainer(tiny_config(tmp_path, shaping=0.0, reward_scale=1.0), progress_bar=False)
    env, gamma = trainer.env, trainer.c.gamma
    r_goal, radius = env.config.r_goal, env.config.goal_radius_m
    inside, outside = 0.5 * radius, 2.0 * radius
    # Environments: every agent enters, stays in, leaves, stays out.
    before = np.array([[outside, inside, inside, outside]]).T.repeat(env.config.agents, 1)  # (E = 4, N)
    after = np.array([[inside, inside, outside, outside]]).T.repeat(env.config.agents, 1)
    eq8 = -env.config.omega * after + r_goal * (after <= radius)
    unread = np.empty(0)  # the fields the learner's reward does not read
    out = Step(unread, eq8, unread, unread, after <= radius, unread, after)

    def paid(goal_bonus: Literal["on_entry", "absorbing", "per_step"]) -> np.ndarray:

        trainer.c = replace(trainer.c, goal_bonus=goal_bonus)
        return (trainer._learner_reward(out, before) + env.config.omega * after)[:, 0]

    np.testing.assert_allclose(paid("per_step"), [r_goal, r_goal, 0.0, 0.0])
    waiting = r_goal * gamma / (1 - gamma)  # all in goal: the swarm goal, terminal
    np.testing.assert_allclose(paid("absorbing"), [r_goal + waiting, r_goal + waiting, 0.0, 0.0])
    np.testing.assert_allclose(paid("on_entry"), [r_goal, 0.0, -r_goal, 0.0])


def test_checkpoints_are_picked_on_validation_swarms_not_on_the_scored_cases(tmp_path: Path) -> None:
    """Selection and the early stop fly VALIDATION_CASES (random swarms from their own seed); none
    of the paper's scenarios, which swarm eval scores, and no seed swarm eval uses."""
    from harness.scenarios.evaluation import TEST_SEED, standard_cases

    config = tiny_config(tmp_path, curriculum=False, stop_at=0.0, stop_episodes=1)
    trainer = Trainer(config, progress_bar=False)
    trainer.run()
    assert trainer.p.done and len(trainer.p.history) == 1  # stop_at 0: done at the first evaluation
    flown = {k for k in trainer.p.history[0] if k.startswith(("val/", "eval/"))}
    assert flown == {"eval/success_rate"} | {f"val/random_{n}_{v:g}" for n, v in VALIDATION_CASES}
    eval_seed = TEST_SEED  # swarm eval's test split
    training_seeds = {config.seed + 100 * stage for stage in range(len(config.stages))}
    assert VALIDATION_SEED != eval_seed and VALIDATION_SEED not in training_seeds
    assert not VALIDATION_SEED - 10_000 <= trainer.p.transitions  # nor a stage evaluation's 10_000 + transitions
    # the same kinds of swarm are rows of swarm eval too, flown there from other episodes
    assert not {f"random N={n} @{v:g} m/s" for n, v in VALIDATION_CASES} - {c.name for c in standard_cases(1)}
    out = tmp_path / "tiny"
    assert (out / "policy.npz").read_bytes() == (out / "best.npz").read_bytes()  # the evaluated actor ships
    spec = json.loads(str(np.load(out / "policy.npz")["spec"]))["trained"]
    assert spec["provenance"]["software_version"] and spec["result"]["val/random_3_1"] >= 0.0


@pytest.mark.parametrize(
    "path", sorted((Path(__file__).parents[1] / "agents" / "configs").glob("*.toml")), ids=lambda p: p.stem
)
def test_the_comparison_configs_parse_and_name_their_variant(path: Path) -> None:
    config = TrainConfig.from_toml(path)
    assert config.name == path.stem and config != replace(TrainConfig(), name=path.stem)


@pytest.mark.parametrize("correlation_s", [0.0, 1.0])
def test_exploration_noise_is_correlated_over_its_correlation_time(tmp_path: Path, correlation_s: float) -> None:
    trainer = Trainer(tiny_config(tmp_path, noise_correlation_s=correlation_s), progress_bar=False)
    obs, state = trainer.env.reset(), trainer.env.state()
    noise = np.array([trainer._explore(obs, state) for _ in range(2000)])  # the warm-up: noise alone
    x = noise.reshape(len(noise), -1)
    lag1 = np.mean([np.corrcoef(x[:-1, j], x[1:, j])[0, 1] for j in range(x.shape[1])])
    expected = np.exp(-trainer.env.config.period_s / correlation_s) if correlation_s else 0.0
    assert abs(lag1 - expected) < 0.05


@pytest.mark.slow  # > 15 s; .ci/run runs it, plain pytest does not
def test_the_comparison_variants_and_options_train(tmp_path: Path) -> None:
    for kw in ({"algorithm": "ddpg"}, {"credit": "difference"}, {"curriculum": False}, {"symmetry": True, "n_step": 3}):
        config = tiny_config(tmp_path / next(iter(kw)), **kw)
        Trainer(config, progress_bar=False).run()
        assert (tmp_path / next(iter(kw)) / "tiny" / "metrics.csv").exists()


def test_evaluation_rows_have_the_issues_fields_and_the_pace_baseline_succeeds() -> None:
    row = rollout(scenario_case("training", 4.0, episodes=4), lambda obs, v: load_policy("builtin:pace", v).act(obs))
    for key in (
        "scenario",
        "agents",
        "episodes",
        "success_rate",
        "mean_time_to_success_s",
        "arrival_spread_s",
        "collision_rate",
        "smoothness",
        "success_ci",
        "collision_ci",
        "collisions_per_agent_hour",
        "collisions_per_agent_hour_ci",
        "min_separation_m",
        "worst_separation_m",
        "smoothness_ci",
    ):
        assert key in row
    assert row["agents"] == 3 and row["episodes"] == 4 and row["success_rate"] == 1.0
    assert 20 < row["mean_time_to_success_s"] < 40 and row["collision_rate"] == 0.0
    hover = rollout(random_case(3, 4.0, episodes=3), lambda obs, v: np.zeros((len(v), 2)))
    assert hover["success_rate"] == 0.0 and hover["mean_time_to_success_s"] is None
    assert "random N=3" in format_table([row, hover])


def test_swarm_eval_prints_a_table_and_writes_json(tmp_path: Path) -> None:
    out = tmp_path / "rows.json"
    done = subprocess.run(
        [sys.executable, "-m", "harness.cli", "eval", "--only", "high_speed", "--episodes", "2", "--json", str(out)],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert done.returncode == 0, done.stderr
    assert "high_speed @12 m/s" in done.stdout and "split: test (seed 1099511627793)" in done.stdout
    rows = json.loads(out.read_text())
    # side by side, the same episodes; the shielded actor's network also alone
    assert [r["policy"] for r in rows] == ["bundled:navigation", "bundled:navigation (no shield)", *BASELINES]
    assert [r.get("shield") for r in rows[:2]] == ["on", "off"] and 0.0 <= rows[0]["shield_changed"] <= 1.0
    assert {r["scenario"] for r in rows} == {"high_speed @12 m/s"} and {r["split"] for r in rows} == {"test"}
    assert rows[0]["success_rate"] == 1.0
    bad = subprocess.run(
        [sys.executable, "-m", "harness.cli", "eval", "--policy", str(tmp_path / "none.npz")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert bad.returncode == 2 and "not an exported actor" in bad.stderr


def test_swarm_eval_flies_the_validation_split_on_request(tmp_path: Path) -> None:
    out = tmp_path / "rows.json"
    args = ["eval", "--split", "validation", "--only", "@1 m/s", "--episodes", "2", "--baselines", "none"]
    done = subprocess.run(
        [sys.executable, "-m", "harness.cli", *args, "--policy", "builtin:pace", "--json", str(out)],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert done.returncode == 0, done.stderr
    rows = json.loads(out.read_text())
    got = [(r["split"], r["policy"], r["scenario"]) for r in rows]
    assert got == [("validation", "builtin:pace", "random N=3 @1 m/s")]


def test_swarm_eval_draws_success_and_collisions_against_the_swarm_size(tmp_path: Path) -> None:
    out, png = tmp_path / "rows.json", tmp_path / "scaling.png"
    args = ["eval", "--sizes", "3,6", "--speed", "4", "--episodes", "2", "--policy", "builtin:pace"]
    done = subprocess.run(
        [sys.executable, "-m", "harness.cli", *args, "--baselines", "builtin:straight", "--json", str(out)]
        + ["--plot", str(png)],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert done.returncode == 0, done.stderr
    rows = json.loads(out.read_text())
    assert [(r["scenario"], r["policy"]) for r in rows] == [
        ("random N=3 @4 m/s", "builtin:pace"),
        ("random N=3 @4 m/s", "builtin:straight"),
        ("random N=6 @4 m/s", "builtin:pace"),
        ("random N=6 @4 m/s", "builtin:straight"),
    ]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    bad = subprocess.run(
        [sys.executable, "-m", "harness.cli", "eval", "--sizes", "3,x"], capture_output=True, text=True, timeout=60
    )
    assert bad.returncode == 2 and "--sizes" in bad.stderr


def test_the_test_split_seed_is_none_that_training_or_selection_flies() -> None:
    from agents.learning.train_config import VALIDATION_SEED, TrainConfig
    from harness.scenarios.evaluation import TEST_SEED, split

    config = TrainConfig()
    budget = sum(stage.max_env_steps for stage in config.stages)
    training = {config.seed + 100 * stage + t for stage in range(len(config.stages)) for t in (0, budget)}
    assert TEST_SEED not in training | {10_000 + budget, VALIDATION_SEED}
    assert TEST_SEED > 2**32 > 10_000 + 1000 * budget  # far beyond any seed training derives
    assert split("test", 1).seed == TEST_SEED and split("validation", 1).seed == VALIDATION_SEED


def test_bundled_policy_specs_resolve_or_fail_clearly(tmp_path: Path) -> None:
    from agents.policies import DEFAULT
    from agents.policies.policy import policy_file
    from agents.scenario import ScenarioError, parse_scenario

    named = policy_file("a/b.npz")
    assert policy_file("builtin:pace") is None and named is not None and named.name == "b.npz"
    with pytest.raises(ConfigError, match="no bundled policy"):
        policy_file("bundled:nope")
    path = tmp_path / "s.toml"
    path.write_text(
        'name = "x"\n[agents]\npolicy = "bundled:nope"\nmax_speed = 2.0\n'
        "[[vehicles]]\nstart = [0.0, 0.0]\ntarget = [10.0, 0.0]\n"
    )
    with pytest.raises(ScenarioError, match="bundled:nope"):
        parse_scenario(path.read_text())
    default = policy_file(DEFAULT)
    assert DEFAULT == "bundled:navigation" and default is not None and default.is_file()


def test_a_missing_bundled_policy_is_an_error_not_a_fallback(monkeypatch: pytest.MonkeyPatch) -> None:
    """Without its file the default policy fails to load, naming it; nothing flies pace instead."""
    from agents import policies
    from agents.companion.config import AgentConfig
    from agents.policies.policy import load_policy

    monkeypatch.setattr(policies, "path", lambda spec: None)
    with pytest.raises(ConfigError, match="no bundled policy 'bundled:navigation'"):
        load_policy(policies.DEFAULT, 4.0)
    assert AgentConfig.__dataclass_fields__["policy"].default == policies.DEFAULT
