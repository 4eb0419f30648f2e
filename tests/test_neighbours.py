"""Who hears whom on the wall clock: each agent applies the radio rule to its peers' states
itself (the same rule, ``medium``, as the harness applies in lockstep), and refuses at the edge
any state or tick message that is not one: counted, never raised, never fed to the policy."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.companion.neighbours import PeerRefused, PeerTable, medium, peer_state, tick_input
from contracts.messages import canonical_json


def state(i: int, position: tuple[float, float], phase: str = "flying", t_ns: int = 0) -> dict:
    return {
        "t_ns": t_ns,
        "id": i,
        "position": list(position),
        "velocity": [0.5, -0.5],
        "altitude_m": 3.0,
        "remaining_m": 4.0,
        "phase": phase,
        "command": [0.0, 0.0],
        "tick_ns": -1,
    }


coordinate = st.floats(-60.0, 60.0, allow_nan=False)
swarms = st.lists(
    st.tuples(coordinate, coordinate, st.sampled_from(["flying", "taking_off", "arming"])), min_size=1, max_size=12
)


@settings(max_examples=200, deadline=None)
@given(swarms, st.floats(1.0, 80.0), st.integers(0, 9))
def test_an_agent_hears_exactly_what_the_harness_would_deliver(
    swarm: list[tuple[float, float, str]], range_m: float, most: int
) -> None:
    states = {i: state(i, (n, e), phase) for i, (n, e, phase) in enumerate(swarm)}
    expected = medium(states, len(states), range_m, most)
    for i, own in states.items():
        if own["phase"] != "flying":
            continue
        table = PeerTable(i)
        for j, s in states.items():
            table.take(j, canonical_json(s), 0)
        assert [s["id"] for s in table.heard(own, range_m, most)] == expected[i]


def test_the_nearest_come_first_and_ties_go_to_the_lower_id() -> None:
    table = PeerTable(0)
    for j, p in ((1, (5.0, 0.0)), (2, (0.0, 3.0)), (3, (0.0, -3.0)), (4, (100.0, 0.0))):
        table.take(j, canonical_json(state(j, p)), 0)
    assert [s["id"] for s in table.heard(state(0, (0.0, 0.0)), 50.0, 8)] == [2, 3, 1]
    assert [s["id"] for s in table.heard(state(0, (0.0, 0.0)), 50.0, 1)] == [2]


def test_a_silent_peer_is_forgotten_after_stale_s() -> None:
    table = PeerTable(0, stale_s=1.0)
    table.take(1, canonical_json(state(1, (1.0, 1.0))), 0)
    table.take(2, canonical_json(state(2, (2.0, 2.0))), 900_000_000)
    assert table.forget_stale(1_500_000_000) == [1]
    assert list(table.states) == [2]


def test_its_own_state_is_not_a_neighbour() -> None:
    table = PeerTable(3)
    assert not table.take(3, canonical_json(state(3, (0.0, 0.0))), 0)
    assert table.states == {} and table.refused == 0


BAD_STATES = [
    b"",
    b"garbage",
    b"[1, 2]",
    json.dumps({**state(1, (0, 0)), "id": 2}).encode(),  # another agent's id on agent 1's key
    json.dumps({**state(1, (0, 0)), "id": True}).encode(),
    json.dumps({**state(1, (0, 0)), "position": [float("nan"), 0.0]}).encode(),
    json.dumps({**state(1, (0, 0)), "position": [1e300, 0.0]}).encode(),
    json.dumps({**state(1, (0, 0)), "position": [1.0]}).encode(),
    json.dumps({**state(1, (0, 0)), "velocity": [500.0, 0.0]}).encode(),
    json.dumps({**state(1, (0, 0)), "remaining_m": -1.0}).encode(),
    json.dumps({**state(1, (0, 0)), "phase": 3}).encode(),
    json.dumps({k: v for k, v in state(1, (0, 0)).items() if k != "t_ns"}).encode(),
    json.dumps({**state(1, (0, 0)), "position": [10**400, 0.0]}).encode(),  # math.isfinite raised OverflowError
    json.dumps({**state(1, (0, 0)), "remaining_m": 10**400}).encode(),
    json.dumps({**state(1, (0, 0)), "velocity": [True, 0.0]}).encode(),
    json.dumps({**state(1, (0, 0)), "remaining_m": -1e-9}).encode(),
]


def test_states_that_are_not_states_are_refused_and_counted() -> None:
    table = PeerTable(0)
    for payload in BAD_STATES:
        assert not table.take(1, payload, 0)
    assert table.refused == len(BAD_STATES) and table.states == {}
    assert "agent 1" in table.last_refusal


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=10), inner, max_size=6),
    max_leaves=20,
)
state_like = st.fixed_dictionaries(
    {k: json_values for k in state(1, (0, 0))}, optional={"heard": json_values, "extra": json_values}
)


@settings(max_examples=300, deadline=None)
@given(
    st.one_of(
        st.binary(max_size=200),
        json_values.map(lambda v: json.dumps(v).encode()),
        state_like.map(lambda v: json.dumps(v).encode()),
    )
)
def test_no_payload_makes_the_table_raise_or_hold_a_non_finite_value(payload: bytes) -> None:
    table = PeerTable(0)
    if table.take(1, payload, 0):
        s = table.states[1]
        assert all(math.isfinite(x) for x in (*s["position"], *s["velocity"], s["remaining_m"]))
        assert [n["id"] for n in table.heard(state(0, (0.0, 0.0)), 1e9, 8)] in ([], [1])
    else:
        assert table.refused == 1


@settings(max_examples=300, deadline=None)
@given(st.one_of(st.binary(max_size=200), json_values.map(lambda v: json.dumps(v).encode())))
def test_a_tick_message_is_a_tick_or_refused(payload: bytes) -> None:
    try:
        tick = tick_input(payload)
    except PeerRefused:
        return
    assert np.all(np.isfinite(tick["target"])) and all(isinstance(e, str) for e in tick["events"])


def test_a_tick_with_a_neighbour_too_big_for_a_float_is_refused() -> None:
    huge = {**state(2, (1, 1)), "position": [10**400, 1]}
    tick = {"t_ns": 5, "tick": 1, "target": [1.0, 2.0], "events": [], "neighbours": [huge]}
    with pytest.raises(PeerRefused, match="not JSON: number is infinity"):
        tick_input(json.dumps(tick).encode())
    with pytest.raises(PeerRefused, match="not JSON: number is infinity"):
        tick_input(json.dumps({**tick, "neighbours": [], "target": [-(10**400), 0]}).encode())
    with pytest.raises(PeerRefused, match="position"):  # past 64 bits a float, within a double's range
        tick_input(json.dumps({**tick, "neighbours": [{**huge, "position": [10**300, 1]}]}).encode())


def test_a_good_tick_and_a_good_state_pass() -> None:
    tick = {"t_ns": 5, "tick": 1, "target": [1.0, 2.0], "events": ["drop_payload"], "neighbours": [state(2, (1, 1))]}
    assert tick_input(canonical_json(tick)) == tick
    assert peer_state(canonical_json(state(2, (1, 1))), 2)["id"] == 2


def test_a_tick_nested_too_deep_is_refused_not_raised() -> None:
    """``json.loads`` raised RecursionError (no ValueError) on 1,000 open brackets."""
    with pytest.raises(PeerRefused, match="not JSON: depth"):
        tick_input(b'{"t_ns":' + b"[" * 5000)
    table = PeerTable(0)
    assert not table.take(1, b"[" * 5000, 0) and table.refused == 1
