"""Scoring, the timeline and the radio medium of the harness, as pure functions."""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import numpy.typing as npt
import pytest

from agents.companion.neighbours import medium
from agents.scenario import TimelineEvent
from contracts.messages import canonical_json
from contracts.units import NS
from harness.run.medium import tick_message
from harness.run.score import Score
from harness.run.timeline import Timeline

T = NS // 10


def _tick(
    score: Score,
    k: int,
    pos: npt.ArrayLike,
    flying: bool = True,
    command: npt.ArrayLike | None = None,
    target: npt.ArrayLike | None = None,
    final: bool = True,
) -> np.ndarray:
    xy = np.asarray(pos, float)
    n = len(xy)
    pos3 = np.column_stack([xy, np.full(n, -5.0)])
    return score.update(
        k * T,
        pos3,
        np.zeros((n, 3)),
        np.ones(n, bool),
        np.full(n, flying),
        np.zeros((n, 2)) if command is None else np.asarray(command, float),
        np.zeros((n, 2)) if target is None else np.asarray(target, float),
        final,
    )


def test_success_needs_everyone_in_the_goal_at_once_after_the_mission_start() -> None:
    s = Score(goal_radius_m=2.0)
    _tick(s, 0, [[0.0, 0.0], [0.0, 10.0]], flying=False, target=[[0, 0], [0, 0]])  # not started: no arrival
    _tick(s, 1, [[0.0, 1.0], [0.0, 10.0]], target=[[0, 0], [0, 0]])  # mission starts, one in
    assert not s.success
    _tick(s, 5, [[0.0, 3.0], [0.0, 1.5]], target=[[0, 0], [0, 0]])  # the first one left again
    assert not s.success
    _tick(s, 9, [[0.0, 0.5], [0.0, 1.5]], target=[[0, 0], [0, 0]])
    out = s.summary()
    assert out["success"] and out["mission_start_s"] == pytest.approx(0.1)
    assert out["time_to_success_s"] == pytest.approx(0.8)
    assert [v["arrival_s"] for v in out["vehicles"]] == pytest.approx([0.0, 0.4])
    assert out["arrival_spread_s"] == pytest.approx(0.4)


def test_a_collision_is_no_success_and_the_summary_says_which_condition_failed() -> None:
    """One definition (agents.task): in the goal at once and no collision, as swarm eval requires."""
    s = Score(goal_radius_m=2.0)
    _tick(s, 1, [[0.0, 5.0], [0.0, 5.5]], target=[[0, 0], [0, 10]])  # 0.5 m apart: a collision
    _tick(s, 2, [[0.0, 0.5], [0.0, 9.5]], target=[[0, 0], [0, 10]])  # then both arrive
    out = s.summary()
    assert s.arrived and not s.success and not out["success"]
    assert out["failed"] == ["1 collision"] and out["time_to_success_s"] is None
    assert out["time_to_arrival_s"] == pytest.approx(0.1)
    far = Score(goal_radius_m=2.0)
    _tick(far, 1, [[0.0, 5.0], [0.0, 5.5]], target=[[0, 0], [0, 10]])
    assert far.summary()["failed"] == ["not every vehicle in its goal at once", "1 collision"]


def test_swarm_eval_and_swarm_run_share_the_definition() -> None:
    from agents.learning.task import succeeded

    assert succeeded(True, 0) and not succeeded(True, 1) and not succeeded(False, 0)
    assert succeeded(np.array([True, True, False]), np.array([False, True, False])).tolist() == [True, False, False]


def test_no_success_before_the_final_targets() -> None:
    s = Score(goal_radius_m=2.0)
    _tick(s, 1, [[0.0, 0.0]], final=False)
    assert not s.success and s.summary()["vehicles"][0]["arrival_s"] is None


def test_collisions_count_each_approach_once_and_separation_is_the_minimum() -> None:
    s = Score(goal_radius_m=2.0)
    for k, gap in enumerate([5.0, 0.8, 0.5, 3.0, 0.9]):
        _tick(s, k, [[0.0, 0.0], [0.0, gap], [50.0, 50.0]])
    out = s.summary()
    assert out["collisions"] == 2
    assert out["min_separation_m"] == pytest.approx(0.5)
    assert out["vehicles"][2]["min_separation_m"] > 60


def test_smoothness_is_the_mean_change_of_the_command() -> None:
    s = Score(goal_radius_m=2.0)
    for k, c in enumerate([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [1.0, 3.0]]):
        _tick(s, k, [[0.0, 0.0]], command=[c])
    assert s.summary()["smoothness_mps"] == pytest.approx((1.0 + 0.0 + 3.0) / 3)


def test_timeline_fires_in_file_order_on_time_and_on_arrival() -> None:
    events = (
        TimelineEvent("drop_payload", None, (0, 1)),
        TimelineEvent("new_target", None, (0, 1), ((9, 9), (8, 8))),
        TimelineEvent("new_target", 30.0, (1,), ((1, 1),)),
    )
    tl = Timeline(events, np.zeros((2, 2)))
    assert tl.fire(0, np.array([1.0, 3.0]), 2.0, started=True) == []
    assert tl.fire(T, np.array([1.0, 1.0]), 2.0, started=False) == []  # no arrival before the mission
    fired = tl.fire(T, np.array([1.0, 1.0]), 2.0, started=True)
    assert [e.action for e in fired] == ["drop_payload", "new_target"]
    np.testing.assert_array_equal(tl.targets, [[9, 9], [8, 8]])
    assert tl.fire(29 * NS, np.array([9.0, 9.0]), 2.0, True) == [] and not tl.done
    assert len(tl.fire(30 * NS, None, 2.0, True)) == 1 and tl.done
    np.testing.assert_array_equal(tl.targets, [[9, 9], [1, 1]])


def test_an_arrival_after_a_new_target_is_an_arrival_at_the_new_target() -> None:
    """Legs on arrival: the second waits until the swarm has reached the first's targets."""
    events = (
        TimelineEvent("new_target", None, (0, 1), ((9, 9), (8, 8))),
        TimelineEvent("new_target", None, (0,), ((0, 0),)),
        TimelineEvent("drop_payload", None, (1,)),
    )
    tl = Timeline(events, np.zeros((2, 2)))
    assert [e.targets for e in tl.fire(T, np.array([1.0, 1.0]), 2.0, started=True)] == [((9, 9), (8, 8))]
    assert tl.fire(2 * T, np.array([12.0, 11.0]), 2.0, True) == []  # measured at the new targets: not there
    assert [e.action for e in tl.fire(3 * T, np.array([1.0, 1.0]), 2.0, True)] == ["new_target", "drop_payload"]
    np.testing.assert_array_equal(tl.targets, [[0, 0], [8, 8]])
    assert tl.done


def _state(i: int, pos: list[float], phase: str = "flying") -> dict[str, Any]:
    return {
        "id": i,
        "t_ns": 0,
        "position": pos,
        "velocity": [0.0, 0.0],
        "remaining_m": 1.0,
        "phase": phase,
        "altitude_m": 5.0,
        "command": [0.0, 0.0],
    }


def test_medium_delivers_the_nearest_airborne_states_within_range() -> None:
    states = {
        0: _state(0, [0.0, 0.0]),
        1: _state(1, [0.0, 10.0]),
        2: _state(2, [0.0, 30.0]),
        3: _state(3, [1.0, 0.0], phase="arming"),
        4: _state(4, [0.0, -4.0]),
    }
    assert medium(states, 6, range_m=15.0, most=8) == [[4, 1], [0, 4], [], [], [0, 1], []]
    assert medium(states, 6, range_m=15.0, most=1) == [[4], [0], [], [], [0], []]
    assert medium({}, 2, 10.0, 8) == [[], []]


def test_tick_messages_are_canonical_json_with_the_states_spliced_in() -> None:
    states = [canonical_json(_state(1, [0.5, 1.0])), canonical_json(_state(2, [3.0, -1.0]))]
    for heard in ([], states):
        raw = tick_message(T, 1, np.array([1.0, -2.5]), ["drop_payload"], heard)
        expected = {
            "t_ns": T,
            "tick": 1,
            "target": [1.0, -2.5],
            "events": ["drop_payload"],
            "neighbours": [json.loads(x) for x in heard],
        }
        assert raw == canonical_json(expected)
