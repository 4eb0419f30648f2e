"""The limits an agent enforces before anything is sent: the geofence refuses each component
that would leave it (and keeps those back in), the speed limit scales a command down, the
ceiling turns a climb into a descent; each limit is an event when it starts to bind."""

from __future__ import annotations

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from agents.companion.agent import Agent
from agents.companion.autopilot_link import Companion, Phase
from agents.companion.config import AgentConfig
from agents.companion.safety import GEOFENCE, MAX_ALTITUDE, SPEED_LIMIT, Limits, fence_for
from agents.policies import PACE
from contracts.geo import Home
from harness.recording.process_replay import CapturedLink

FENCE = Limits(fence_m=(10.0, 20.0))


def test_inside_the_fence_a_command_passes_unchanged() -> None:
    command, bound = FENCE.apply(np.array([0.0, 0.0]), np.array([3.0, -4.0]))
    assert command.tolist() == [3.0, -4.0] and bound == []


@pytest.mark.parametrize(
    ("position", "command", "sent"),
    [
        ((9.5, 0.0), (2.0, 1.0), [0.5, 1.0]),  # 0.5 m from the fence: at most 0.5 m/s towards it
        ((-9.5, 0.0), (-2.0, 1.0), [-0.5, 1.0]),  # the same on the south side
        ((0.0, 19.0), (1.0, 3.0), [1.0, 1.0]),  # east side
        ((10.0, 0.0), (2.0, 0.0), [0.0, 0.0]),  # at the fence: refused
        ((12.0, 25.0), (1.0, 1.0), [0.0, 0.0]),  # outside: further out is refused
    ],
)
def test_components_that_would_leave_the_fence_slow_down_and_stop_at_it(
    position: tuple[float, float], command: tuple[float, float], sent: list[float]
) -> None:
    limited, bound = FENCE.apply(np.array(position), np.array(command))
    assert limited.tolist() == sent and bound == [GEOFENCE]


def test_a_vehicle_outside_the_fence_may_come_back() -> None:
    limited, bound = FENCE.apply(np.array([12.0, -25.0]), np.array([-2.0, 3.0]))
    assert limited.tolist() == [-2.0, 3.0] and bound == []


def test_the_speed_limit_scales_the_command_down_keeping_its_direction() -> None:
    limited, bound = Limits(speed_limit_mps=5.0).apply(np.zeros(2), np.array([6.0, 8.0]))
    assert np.allclose(limited, [3.0, 4.0]) and bound == [SPEED_LIMIT]
    assert Limits(speed_limit_mps=5.0).apply(np.zeros(2), np.array([3.0, 4.0]))[1] == []


def test_the_fence_of_a_scenario_is_its_area_plus_the_margin() -> None:
    assert fence_for((100.0, 60.0), 10.0) == (60.0, 40.0)


def _companion(max_altitude_m: float) -> Companion:
    return Companion(mavlink.MAVLink(None, 1, 191), 1, Home(), 10.0, 0.1, max_altitude_m)


def test_above_the_ceiling_the_setpoint_descends() -> None:
    c = _companion(12.0)
    c.state.position = np.array([0.0, 0.0, -13.0])  # 13 m up (NED)
    setpoint = c._velocity_setpoint(np.zeros(2))
    assert setpoint.vz > 0 and c.altitude_limited
    c.state.position = np.array([0.0, 0.0, -10.5])
    assert c._velocity_setpoint(np.zeros(2)).vz > 0 and not c.altitude_limited  # back to 10 m, not limited


def test_a_limit_is_an_event_when_it_starts_to_bind_not_at_every_decision() -> None:
    config = AgentConfig(bus="x", policy=PACE, max_speed=8.0, speed_limit_mps=2.0, fence_m=(5.0, 5.0))
    agent = Agent(config, CapturedLink(config.system_id, 191))
    position = np.array([0.0, 0.0])
    for _ in range(3):
        agent._limit(0, position, np.array([8.0, 0.0]))
    assert [e["name"] for e in agent.take_events()] == [SPEED_LIMIT]
    agent._limit(1, np.array([4.5, 0.0]), np.array([8.0, 0.0]))  # now the fence too
    agent._limit(2, position, np.array([1.0, 0.0]))  # nothing binds
    agent._limit(3, position, np.array([9.0, 0.0]))  # the speed limit again
    events = agent.take_events()
    assert [(e["t_ns"], e["name"]) for e in events] == [(1, GEOFENCE), (3, SPEED_LIMIT)]
    assert events[0]["detail"]["sent"] == [0.5, 0.0] and events[0]["detail"]["agent"] == 0  # 0.5 m to go


def test_a_command_that_is_not_finite_is_refused_and_the_agent_holds() -> None:
    config = AgentConfig(bus="x", policy=PACE)
    agent = Agent(config, CapturedLink(config.system_id, 191))
    assert agent._limit(0, np.zeros(2), np.array([np.nan, 1.0])).tolist() == [0.0, 0.0]
    assert agent.take_events()[0]["name"] == "invalid_command"


def test_the_altitude_limit_is_named_in_the_events() -> None:
    config = AgentConfig(bus="x", policy=PACE, max_altitude_m=12.0)
    agent = Agent(config, CapturedLink(config.system_id, 191))
    agent.companion.altitude_limited = True
    agent._limit(0, np.zeros(2), np.zeros(2))
    assert [e["name"] for e in agent.take_events()] == [MAX_ALTITUDE]


def test_ending_without_an_armed_vehicle_sends_nothing() -> None:
    c = _companion(50.0)
    c.end("land")
    assert c.phase is Phase.ENDED and c.step(0, None)[1:] == []
