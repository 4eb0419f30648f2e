"""``swarm imitate`` (``agents.learning.imitation``): DAgger from a demonstrator into the exported actor."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from agents.learning.evaluate import policy_act, random_case, rollout
from agents.learning.imitation import Imitation, ImitationConfig
from agents.policies.baselines import OrcaShield
from agents.policies.policy import ActorPolicy
from contracts.errors import ConfigError
from contracts.observation import observation_size, observe


def tiny(tmp_path: Path, **kw: Any) -> ImitationConfig:
    base = ImitationConfig(
        out_dir=str(tmp_path),
        sizes=(3,),
        agent_episodes=12,
        rounds=2,
        episode_steps=60,
        validation_episodes=2,
        demonstrator="builtin:straight",
        hidden=64,
        avoidance_weight=0.0,
        paced_observation=False,
        shield=False,  # the actor's own decisions, to compare with the demonstrator's
        packed_fraction=0.0,
    )
    return replace(base, **kw)


def test_the_actor_learns_the_demonstrators_decisions_and_is_exported_with_its_provenance(tmp_path: Path) -> None:
    config = tiny(tmp_path, rounds=4, epochs=10, batch_size=64)
    policy = Imitation(config).run()
    actor = ActorPolicy(policy, 4.0)
    trained = actor.spec["trained"]
    assert trained["method"] == "dagger" and trained["demonstrator"] == "builtin:straight"
    assert "command" in trained["provenance"] and "val/worst" in trained["result"]
    # held-out decisions (the test split's seed is none of the run's): close to the demonstrator's
    row = rollout(random_case(3, 4.0, 4), policy_act(str(policy)), seed=12345)
    demo = rollout(random_case(3, 4.0, 4), policy_act("builtin:straight"), seed=12345)
    assert row["success_rate"] == demo["success_rate"] == 1.0
    history = (tmp_path / "imitation" / "metrics.csv").read_text().splitlines()
    assert len(history) == 1 + 4 and "val/worst" in history[0]


def test_a_resumed_run_ends_where_an_uninterrupted_one_does(tmp_path: Path) -> None:
    whole = Imitation(tiny(tmp_path, name="whole")).run()
    Imitation(tiny(tmp_path, name="parts", rounds=1)).run()
    parts = Imitation(tiny(tmp_path, name="parts"), resume=True).run()
    a, b = np.load(whole), np.load(parts)
    for key in a.files:
        if key != "spec":
            np.testing.assert_array_equal(a[key], b[key])


def test_bad_configs_and_a_missing_checkpoint_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigError):
        ImitationConfig(sizes=())
    with pytest.raises(ConfigError):
        ImitationConfig(beta_decay=0.0)
    with pytest.raises(ConfigError, match="together at most 1"):
        ImitationConfig(crossing_fraction=0.5, packed_fraction=0.3, conflict_fraction=0.3)
    with pytest.raises(ConfigError, match="together at most 1"):
        ImitationConfig(conflict_fraction=-0.1)
    with pytest.raises(ConfigError, match="nothing to resume"):
        Imitation(tiny(tmp_path, name="none"), resume=True)
    path = tmp_path / "bad.toml"
    path.write_text("roundz = 3\n")
    done = subprocess.run(
        [sys.executable, "-m", "harness.cli", "imitate", str(path)], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 2 and "unknown imitation options ['roundz']" in done.stderr


def test_swarm_imitate_runs_from_a_config_file(tmp_path: Path) -> None:
    path = tmp_path / "tiny.toml"
    c = tiny(tmp_path)
    path.write_text(
        "\n".join(
            f"{k} = {json.dumps(list(v) if isinstance(v, tuple) else v)}"
            for k, v in vars(c).items()
            if k not in ("name",) and v is not None  # TOML has no null: a None field is left out
        )
    )
    done = subprocess.run(
        [sys.executable, "-m", "harness.cli", "imitate", str(path), "--name", "cli"],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "cli" / "policy.npz").exists() and "policy:" in done.stdout


def test_a_shielded_actor_is_picked_exported_and_flown_behind_its_shield(tmp_path: Path) -> None:
    """With ``shield``, what the run flies, validates and exports is the actor behind ORCA; with
    ``paced_observation`` it observes the paced layout."""
    config = tiny(
        tmp_path,
        name="shielded",
        shield=True,
        paced_observation=True,
        demonstrator="builtin:paced-orca",
        packed_fraction=0.5,
    )
    policy = Imitation(replace(config, rounds=1)).run()
    actor = ActorPolicy(policy, np.array([4.0, 2.0]))
    assert actor.shield == OrcaShield() and actor.spec["trained"]["shield"] is True
    assert actor.paced and actor.weights[0].shape[0] == observation_size(2, paced=True)
    obs = observe(
        np.zeros((2, 2)), np.zeros((2, 2)), np.array([[40.0, 0.0], [0.0, -30.0]]),
        np.array([[[3.0, 0.5]], [[0.0, -2.5]]]), np.zeros((2, 1, 2)), np.zeros((2, 1)), np.ones((2, 1), bool),
        actor.view, 50.0,
    )  # fmt: skip
    wanted = actor.forward(actor.vector(obs)) * np.array([[4.0], [2.0]])
    np.testing.assert_array_equal(actor.act(obs), OrcaShield().filter(obs, wanted, np.array([4.0, 2.0])))


@pytest.mark.parametrize(
    "path", sorted((Path(__file__).parents[1] / "agents" / "configs" / "imitate").glob("*.toml")), ids=lambda p: p.stem
)
def test_the_imitation_configs_parse_and_name_their_variant(path: Path) -> None:
    config = ImitationConfig.from_toml(path)
    assert config.name == path.stem and config != replace(ImitationConfig(), name=path.stem)
