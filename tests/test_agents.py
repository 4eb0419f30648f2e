"""Observation building, the pace policy, and the companion taking a real vehicle into flight."""

from __future__ import annotations

import socket
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest

from agents.companion.autopilot_link import Companion, Phase
from agents.policies.policy import ActorPolicy, PacePolicy, load_policy
from contracts.errors import ConfigError
from contracts.geo import Home
from contracts.observation import Observation, observe
from harness.run.ports import free_ports
from vehicles.dynamics.model_params import VehicleParams
from vehicles.dynamics.shared import SharedModel
from vehicles.mavlink.link import MAX_PAYLOAD, MavlinkLink
from vehicles.node import LockstepRounds
from vehicles.vehicle import Vehicle, VehicleConfig

PERIOD_NS = 100_000_000


def _observe(others: npt.ArrayLike, k: int = 2, range_m: float = 10.0, valid: list[bool] | None = None) -> Observation:
    rows = np.asarray(others, dtype=float)[None]
    m = rows.shape[1]
    return observe(
        np.zeros((1, 2)),
        np.array([[1.0, 0.0]]),
        np.array([[10.0, 0.0]]),
        rows,
        np.zeros((1, m, 2)),
        np.arange(m, dtype=float)[None] + 1,
        np.ones((1, m), bool) if valid is None else np.asarray(valid)[None],
        k,
        range_m,
    )


def test_observation_keeps_the_k_nearest_in_range_nearest_first() -> None:
    obs = _observe([[5.0, 0.0], [0.0, 2.0], [20.0, 0.0], [0.0, -3.0]])
    np.testing.assert_array_equal(obs.neighbour_offset[0], [[0.0, 2.0], [0.0, -3.0]])
    np.testing.assert_array_equal(obs.neighbour_remaining[0], [2.0, 4.0])
    np.testing.assert_array_equal(obs.neighbour_velocity[0], [[-1.0, 0.0], [-1.0, 0.0]])
    assert obs.neighbour_present.all()
    np.testing.assert_array_equal(obs.to_target, [[10.0, 0.0]])


def test_observation_pads_with_zeros_out_of_range_and_invalid() -> None:
    obs = _observe([[5.0, 0.0], [0.0, 20.0], [1.0, 1.0]], k=3, valid=[True, True, False])
    assert obs.neighbour_present[0].tolist() == [True, False, False]
    np.testing.assert_array_equal(obs.neighbour_offset[0, 1:], 0.0)
    np.testing.assert_array_equal(obs.neighbour_remaining[0, 1:], 0.0)
    none = _observe(np.zeros((0, 2)), k=2)
    assert none.neighbour_offset.shape == (1, 2, 2) and not none.neighbour_present.any()


def test_pace_slows_the_nearer_agent_so_both_arrive_together() -> None:
    policy = PacePolicy(max_speed=4.0)
    far = _observe([[0.0, 5.0]])  # a neighbour with 1 m to go: this agent is the slowest (10 m)
    near = observe(
        np.zeros((1, 2)),
        np.zeros((1, 2)),
        np.array([[10.0, 0.0]]),
        np.array([[[0.0, 5.0]]]),
        np.zeros((1, 1, 2)),
        np.array([[40.0]]),
        np.ones((1, 1), bool),
        2,
        50.0,
    )
    v_far, v_near = policy.act(far)[0], policy.act(near)[0]
    assert v_far == pytest.approx([4.0, 0.0])
    assert v_near == pytest.approx([1.0, 0.0])  # 10 m while the neighbour has 40 m: a quarter of the speed


def test_pace_settles_near_the_target_and_keeps_apart() -> None:
    policy = PacePolicy(max_speed=4.0)
    close = observe(
        np.zeros((1, 2)),
        np.zeros((1, 2)),
        np.array([[1.0, 0.0]]),
        np.zeros((1, 0, 2)),
        np.zeros((1, 0, 2)),
        np.zeros((1, 0)),
        np.zeros((1, 0), bool),
        2,
        50.0,
    )
    assert policy.act(close)[0] == pytest.approx([0.5, 0.0])
    crowded = observe(
        np.zeros((1, 2)),
        np.zeros((1, 2)),
        np.array([[0.0, 0.0]]),
        np.array([[[1.0, 0.0]]]),
        np.zeros((1, 1, 2)),
        np.zeros((1, 1)),
        np.ones((1, 1), bool),
        2,
        50.0,
    )
    push = policy.act(crowded)[0]
    assert push[0] < 0 and abs(push[1]) < 1e-12
    assert np.hypot(*policy.act(_observe([[0.0, 0.5]]))[0]) <= 4.0 + 1e-12


def test_policies_by_name() -> None:
    assert isinstance(load_policy("builtin:pace", 2.0), PacePolicy)
    with pytest.raises(ConfigError, match="unknown built-in"):
        load_policy("builtin:nope", 2.0)


class LockstepPair:
    """A real Vehicle and a Companion on loopback UDP, stepped as a vehicle process does in lockstep."""

    def __init__(self, persona: str, altitude_m: float = 3.0, payload_kg: float = 0.0) -> None:
        vehicle_port, agent_port = free_ports(2, socket.SOCK_DGRAM)
        home = Home()
        shared = SharedModel(VehicleParams(), 1)
        self.vehicle = Vehicle(
            VehicleConfig(
                persona=persona,
                bind_host="127.0.0.1",
                bind_port=vehicle_port,
                target_port=agent_port,
                datagram_bytes=MAX_PAYLOAD,
                update_hz=10.0,
                home=home,
                payload_kg=payload_kg,
            ),
            model=shared.slot(0),
        )
        self.rounds = LockstepRounds(shared, [self.vehicle], PERIOD_NS)
        self.link = MavlinkLink(1, 191, ("127.0.0.1", agent_port), ("127.0.0.1", vehicle_port), pack_bytes=MAX_PAYLOAD)
        self.companion = Companion(self.link.mav, 1, home, altitude_m, PERIOD_NS / 1e9)
        self.rounds.start()
        self.vehicle.link.flush(always=True)

    def close(self) -> None:
        self.vehicle.link.close()
        self.link.close()

    def tick(self, command: np.ndarray | None = None) -> None:
        assert self.link.receive_one(self.companion.ingest, 2.0), "no telemetry datagram"
        for msg in self.companion.step(self.rounds.now_ns, command):
            self.link.send(msg)
        self.link.flush(always=True)
        assert self.vehicle.link.receive_one(self.vehicle.handle, 2.0), "no agent datagram"
        self.rounds.advance()
        self.vehicle.link.flush(always=True)

    def run_until(self, phase: Phase, limit_s: float = 30.0) -> None:
        for _ in range(int(limit_s * 10)):
            if self.companion.phase is phase:
                return
            self.tick()
        raise AssertionError(f"still {self.companion.phase} after {limit_s} s ({self.companion.failure})")


@pytest.mark.parametrize("persona", ["px4", "ardupilot"])
def test_companion_takes_off_and_flies_velocity_setpoints(persona: str) -> None:
    pair = LockstepPair(persona)
    try:
        pair.run_until(Phase.FLYING)
        assert pair.vehicle.autopilot.armed
        assert pair.vehicle.autopilot.mode.name == "OFFBOARD"  # PX4 OFFBOARD / ArduPilot GUIDED
        assert -pair.companion.state.position[2] == pytest.approx(3.0, abs=0.6)
        start = pair.companion.position_ne()
        assert start is not None
        start = start.copy()
        for _ in range(50):
            pair.tick(np.array([2.0, 0.0]))
        end = pair.companion.position_ne()
        assert end is not None
        moved = end - start
        assert 7.0 < moved[0] < 10.5 and abs(moved[1]) < 0.2  # 5 s at 2 m/s, after the velocity loop's lag
        assert -pair.companion.state.position[2] == pytest.approx(3.0, abs=0.3)
    finally:
        pair.close()


def test_companion_releases_the_payload() -> None:
    pair = LockstepPair("px4", payload_kg=0.3)
    try:
        pair.run_until(Phase.FLYING)
        pair.companion.release_payload()
        for _ in range(3):
            pair.tick()
        assert pair.vehicle.model.payload_kg == 0.0
    finally:
        pair.close()


def test_a_ticks_one_shot_event_counts_once_however_many_decisions_it_feeds() -> None:
    """On the wall clock the newest tick is the input of every decision until the next one
    arrives: its drop_payload must queue one release, not one per decision."""
    from pymavlink.dialects.v20 import common as mavlink

    from agents.companion.agent import Agent
    from agents.companion.config import AgentConfig
    from harness.recording.process_replay import CapturedLink

    agent = Agent(AgentConfig(id=0, bus="tcp/127.0.0.1:7447", policy="builtin:pace"), CapturedLink(1, 191))
    tick = {"t_ns": 100, "tick": 1, "target": [5.0, 0.0], "events": ["drop_payload"], "neighbours": []}
    for now in (100, 150, 200):
        agent.decide(now, tick)
    releases = [c for c in agent.companion._commands if c.command == mavlink.MAV_CMD_DO_GRIPPER]
    assert len(releases) == 1
    agent.decide(300, {**tick, "t_ns": 300})  # a new tick with the event again: a new release
    assert sum(c.command == mavlink.MAV_CMD_DO_GRIPPER for c in agent.companion._commands) == 2


@pytest.mark.parametrize("spec", ["bundled:navigation", "builtin:paced-orca", "builtin:orca", "builtin:pace"])
def test_a_batch_of_decisions_has_the_bits_of_each_decision_alone(spec: str) -> None:
    """A process serving a group asks its agents' policy as one batch (``act_together``): every
    row must have the bits it has alone, with any number of neighbours (padding), ties in
    distance, and neighbours out of range."""
    from agents.companion.agent import Agent, Ask, act_together
    from agents.companion.config import AgentConfig
    from harness.recording.process_replay import CapturedLink

    rng = np.random.default_rng(7)
    policy = load_policy(spec, 4.0)
    agents, asks = [], []
    for i in range(23):
        config = AgentConfig(id=i, bus="tcp/127.0.0.1:7447", policy=spec, max_speed=4.0)
        agent = Agent(config, CapturedLink(i + 1, 191), policy)
        agent.companion.state.velocity = np.array([*rng.uniform(-4, 4, 2), 0.0])
        agent.target = rng.uniform(-60, 60, 2)
        position = rng.uniform(-20, 20, 2)
        count = int(rng.integers(0, 12))
        offsets = rng.uniform(-25, 25, (count, 2))
        if count >= 2:
            offsets[1] = -offsets[0]  # a tie in distance
        neighbours = [
            {
                "position": list(position + o),
                "velocity": list(rng.uniform(-4, 4, 2)),
                "remaining_m": float(rng.uniform(0, 80)),
            }
            for o in offsets
        ]
        agents.append(agent)
        asks.append(Ask(position, neighbours, None))
    together = act_together(list(zip(agents, asks)))
    alone = [act_together([(a, ask)])[0] for a, ask in zip(agents, asks)]
    assert np.array_equal(np.array(together), np.array(alone))
    assert np.all(np.isfinite(together)) and np.any(np.array(together) != 0.0)


def test_an_agent_observes_for_its_actors_shield_every_neighbour_it_hears(tmp_path: Path) -> None:
    """The network reads its k = 2 nearest; the agent gives the policy all it hears (up to the
    shield's bound), so that the shield avoids a third neighbour coming head on."""
    from agents.companion.agent import Agent, Ask, act_together
    from agents.companion.config import AgentConfig
    from agents.learning.export import export_actor
    from agents.learning.networks import Actor
    from agents.policies.baselines import SHIELD_NEIGHBOURS, OrcaShield
    from contracts.observation import observation_size
    from harness.recording.process_replay import CapturedLink

    path = tmp_path / "shielded.npz"
    export_actor(Actor(observation_size(2)), path, shield=OrcaShield())
    config = AgentConfig(id=0, bus="tcp/127.0.0.1:7447", policy=str(path), max_speed=4.0)
    agent = Agent(config, CapturedLink(1, 191))
    assert agent.slots == SHIELD_NEIGHBOURS and agent.batch_key[1] == SHIELD_NEIGHBOURS
    agent.companion.state.velocity = np.array([4.0, 0.0, 0.0])
    agent.target = np.array([100.0, 0.0])
    heard = [((5.0, 10.0), (0.0, 0.0)), ((5.0, -10.0), (0.0, 0.0)), ((12.0, 0.0), (-4.0, 0.0))]
    neighbours = [{"position": list(p), "velocity": list(v), "remaining_m": 50.0} for p, v in heard]
    flown = act_together([(agent, Ask(np.zeros(2), neighbours, None))])[0]
    obs = observe(
        np.zeros((1, 2)), np.array([[4.0, 0.0]]), np.array([[100.0, 0.0]]),
        np.array([[p for p, _ in heard]]), np.array([[v for _, v in heard]]), np.full((1, 3), 50.0),
        np.ones((1, 3), bool), SHIELD_NEIGHBOURS, config.observation_range_m,
    )  # fmt: skip
    policy = agent.policy
    assert isinstance(policy, ActorPolicy)
    np.testing.assert_array_equal(flown, policy.act(obs)[0])
    two = OrcaShield(neighbours=2).filter(obs, policy.wanted(obs), 4.0)[0]
    assert not np.array_equal(flown, two)  # the third neighbour made the difference
