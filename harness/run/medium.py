"""The radio medium of a lockstep run: what arrived for a tick, which of the previous tick's
states each agent hears (the agent's own neighbour rule, through the timeline's radio faults),
and the ``agent/<i>/tick`` message that carries them. On the wall clock the agents hear each
other directly, and the harness is not in that path."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from agents.companion.neighbours import HEARD, medium
from agents.scenario import AgentSpec
from contracts.messages import canonical_json
from harness.run.faults import Radio


@dataclass
class Tick:
    """What arrived for one tick time."""

    states: dict[int, dict] = field(default_factory=dict)
    raw_states: dict[int, bytes] = field(default_factory=dict)
    """The state messages as published (forwarded to neighbours as they are)."""
    truths: dict[int, dict] = field(default_factory=dict)


def heard(t_ns: int, previous: Tick, lost: set[int], agents: AgentSpec, radio: Radio, n: int) -> list[list[bytes]]:
    """Per agent, the state messages it hears at ``t_ns`` of ``previous`` (the tick before), as
    published: of the agents within its observation range that no fault has lost, through the
    radio's faults."""
    states = {i: s for i, s in previous.states.items() if i not in lost}
    rows = medium(states, n, agents.observation_range_m, max(HEARD, agents.neighbours))
    if radio:
        return radio.carry(t_ns, rows, previous.raw_states)
    return [[previous.raw_states[j] for j in row] for row in rows]


def tick_message(t_ns: int, tick: int, target: np.ndarray, events: list[str], neighbours: list[bytes]) -> bytes:
    """``agent/<i>/tick`` as canonical JSON, with the neighbours' state messages as they were
    published (spliced in, not re-encoded: at 50 agents this is most of the harness's work)."""
    head = canonical_json({"events": events})[:-1]
    tail = canonical_json({"t_ns": t_ns, "target": [float(x) for x in target], "tick": tick})[1:]
    return b"".join((head, b',"neighbours":[', b",".join(neighbours), b"],", tail))
