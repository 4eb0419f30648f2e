"""Who hears whom: the radio rule (``medium``), and the table an agent keeps of its peers.

The rule is one function for both clocks. In lockstep the harness applies it to every agent's
state of the previous tick and delivers each agent its neighbours in the tick message (the
run is then the same whatever the order in which messages cross the bus). On the wall clock
each agent hears its peers' ``agent/<j>/state`` directly and applies the rule itself
(``PeerTable.heard``), so it keeps flying when the harness is gone.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from contracts import portable
from contracts.messages import parse_json, within

AIRBORNE_PHASES = ("taking_off", "entering_offboard", "flying")
"""Agent phases whose states neighbours hear (on the ground a vehicle is no obstacle)."""
HEARD = 8
"""Most neighbours one agent hears per tick (at least its k): the nearest within range."""
STALE_S = 1.0
"""On the wall clock a peer's state older than this is forgotten (its agent died, or its link)."""
MAX_COORDINATE_M = 1e6
MAX_SPEED_MPS = 100.0
"""Bounds of a believable peer state: anything beyond is refused, not fed to the policy."""


def medium(states: dict[int, dict], n: int, range_m: float, most: int) -> list[list[int]]:
    """The radio: for each of ``n`` agents, the airborne agents it hears, nearest first: those
    within ``range_m`` of it, at most ``most`` (a bounded neighbour table, so that an agent's
    input does not grow with the swarm). Ties go to the lower id."""
    heard = [i for i in sorted(states) if states[i]["phase"] in AIRBORNE_PHASES]
    out: list[list[int]] = [[] for _ in range(n)]
    if not heard:
        return out
    pos = np.array([states[i]["position"] for i in heard])
    d = portable.ufunc("hypot")(*(pos[:, None, :] - pos[None, :, :]).transpose(2, 0, 1))
    np.fill_diagonal(d, np.inf)
    order = np.argsort(d, axis=1, kind="stable")[:, :most]
    for a, i in enumerate(heard):
        out[i] = [heard[b] for b in order[a] if d[a, b] <= range_m]
    return out


class PeerRefused(ValueError):
    """A peer's state message that is not one (its reason says why)."""


def peer_state(payload: bytes, key_id: int) -> dict:
    """A peer's ``agent/<key_id>/state`` message, checked: an object with the schema's fields,
    its own id, finite coordinates and speeds within bounds. ``PeerRefused`` otherwise."""
    msg = json_object(payload)
    if msg.get("id") != key_id:
        raise PeerRefused(f"id {msg.get('id')!r} on the key of agent {key_id}")
    return _checked_state(msg)


def tick_input(payload: bytes) -> dict:
    """An ``agent/<i>/tick`` message, checked as ``peer_state`` checks a state: its time, a
    finite target, events as strings, neighbours that are states. ``PeerRefused`` otherwise."""
    msg = json_object(payload)
    if not isinstance(msg.get("t_ns"), int) or isinstance(msg.get("t_ns"), bool):
        raise PeerRefused("t_ns must be an integer")
    _vector(msg, "target", MAX_COORDINATE_M)
    events, neighbours = msg.get("events"), msg.get("neighbours")
    if not (isinstance(events, list) and all(isinstance(e, str) for e in events)):
        raise PeerRefused(f"events {events!r} is not a list of strings")
    if not isinstance(neighbours, list):
        raise PeerRefused("neighbours is not a list")
    for n in neighbours:
        _checked_state(n if isinstance(n, dict) else {})
    return msg


def json_object(payload: bytes) -> dict:
    """A JSON object from the bus; ``PeerRefused`` ("not JSON: ...") for anything else."""
    try:
        msg = parse_json(payload)
    except ValueError as exc:
        raise PeerRefused(f"not JSON: {exc}") from None
    if not isinstance(msg, dict):
        raise PeerRefused("not JSON: not an object")
    return msg


def _checked_state(msg: dict) -> dict:
    if not _integer(msg.get("t_ns")) or not _integer(msg.get("id")) or not isinstance(msg.get("phase"), str):
        raise PeerRefused("a state needs t_ns and id as integers and phase as a string")
    _vector(msg, "position", MAX_COORDINATE_M)
    _vector(msg, "velocity", MAX_SPEED_MPS)
    remaining = msg.get("remaining_m")
    if not (within(remaining, 2 * MAX_COORDINATE_M) and remaining >= 0.0):  # type: ignore[operator]
        raise PeerRefused(f"remaining_m {remaining!r}")
    return msg


def _vector(msg: dict, name: str, bound: float) -> None:
    v = msg.get(name)
    if not (isinstance(v, list) and len(v) == 2 and within(v[0], bound) and within(v[1], bound)):
        raise PeerRefused(f"{name} {v!r} is not two finite numbers within {bound:g}")


def _integer(x: object) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


class Peers(Protocol):
    """Where an agent's neighbours come from on the wall clock: the bus (``PeerTable``), or a
    recording (process replay recalls the states each decision heard)."""

    def heard(self, own: dict, range_m: float, most: int) -> list[dict]: ...

    def flying(self) -> int:
        """How many peers were heard flying so far (the swarm's start)."""
        ...


@dataclass
class PeerTable:
    """The newest state of each peer an agent heard on the bus, with when it arrived
    (monotonic ns), on the wall clock. States are refused at the edge (``peer_state``) and
    counted; a state older than ``stale_s`` is forgotten."""

    own_id: int
    stale_s: float = STALE_S
    states: dict[int, dict] = field(default_factory=dict)
    arrived_ns: dict[int, int] = field(default_factory=dict)
    refused: int = 0
    last_refusal: str = ""
    seen_flying: set[int] = field(default_factory=set)
    """Peers heard in phase ``flying`` at least once."""

    def take(self, key_id: int, payload: bytes, now_ns: int) -> bool:
        """File one received state; False (and counted) if refused."""
        if key_id == self.own_id:
            return False
        try:
            msg = peer_state(payload, key_id)
        except PeerRefused as exc:
            self.refused += 1
            self.last_refusal = f"agent {key_id}: {exc}"
            return False
        self.states[key_id], self.arrived_ns[key_id] = msg, now_ns
        if msg["phase"] == "flying":
            self.seen_flying.add(key_id)
        return True

    def flying(self) -> int:
        return len(self.seen_flying)

    def forget_stale(self, now_ns: int) -> list[int]:
        """Drop the peers silent for longer than ``stale_s``; returns their ids."""
        old = [j for j, t in self.arrived_ns.items() if now_ns - t > self.stale_s * 1e9]
        for j in old:
            del self.states[j], self.arrived_ns[j]
        return old

    def heard(self, own: dict, range_m: float, most: int) -> list[dict]:
        """The peers this agent hears now (the radio rule applied with its own state ``own``)."""
        everyone = {**self.states, self.own_id: own}
        chosen = medium(everyone, max(everyone) + 1, range_m, most)[self.own_id]
        return [self.states[j] for j in chosen]
