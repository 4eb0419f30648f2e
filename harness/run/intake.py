"""The harness's edge on the bus: what it takes from the agents and vehicles, checked.

Anyone who reaches a run's router can publish on its keys. Before a message is used it must be
stamped (simulated time and its publisher's sequence number), come from a key of the run's layout
(``agent/<i>/state``, ``agent/<i>/event``, ``vehicle/<i>/truth``, i a member of the run), carry a
sequence number no lower than the next one expected on that key (a replay, or a stranger's
publisher, starts at 0 again), a time no later than the clock allows, and be a message of its
kind: a state as ``agents.companion.neighbours.peer_state`` checks it, a truth with finite numbers within
bounds, an event object. Anything else is refused and counted by reason; nothing refused reaches
the scoring, the medium or a model.

Sequence numbers are integrity, not authentication: a stranger who forges the next number of a
key can still pass for its publisher. Keeping strangers off a run's keys is Zenoh's access
control's task (docs/faults.md).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

from agents.companion.neighbours import PeerRefused, json_object, peer_state
from contracts import bus
from contracts.messages import within

MAX_POSITION_M = 1e6
MAX_VELOCITY_MPS = 1e3
TRUTH_COUNTS = ("refused_datagrams", "refused_frames")


@dataclass(frozen=True)
class Taken:
    """A message that passed the edge."""

    role: str
    index: int
    stream: str
    time_ns: int
    message: dict
    payload: bytes


@dataclass
class Intake:
    """Checks what arrives; ``refused`` counts what did not pass, by reason.

    Args:
        keys: the run's key space.
        members: how many vehicles (and agents) the run has.
    """

    keys: bus.Keys
    members: int
    refused: Counter[str] = field(default_factory=Counter)
    last_refusal: str = ""
    _next_seq: dict[str, int] = field(default_factory=dict)

    def take(self, r: bus.Received, latest_ns: int | None) -> Taken | None:
        """``r`` checked, or None (refused and counted). ``latest_ns``: no stamp may be later
        (lockstep: the clock's next tick and one ahead); None on the wall clock."""
        try:
            return self._check(r, latest_ns)
        except PeerRefused as exc:
            reason = str(exc)
            self.refused[reason.split(":", 1)[0]] += 1
            self.last_refusal = f"{r.key}: {reason}"
            return None

    @property
    def refused_total(self) -> int:
        return sum(self.refused.values())

    def _check(self, r: bus.Received, latest_ns: int | None) -> Taken:
        role, index, stream = self._where(r.key)
        if r.seq < 0 or r.time_ns < 0:
            raise PeerRefused("unstamped")
        if latest_ns is not None and r.time_ns > latest_ns:
            raise PeerRefused(f"from the future: stamped {r.time_ns} ns, the clock allows {latest_ns}")
        expected = self._next_seq.get(r.key, 0)
        if r.seq < expected:
            raise PeerRefused(f"replayed: sequence number {r.seq}, expected {expected} or later")
        message = self._message(role, index, stream, r.payload)
        self._next_seq[r.key] = r.seq + 1
        return Taken(role, index, stream, r.time_ns, message, r.payload)

    def _where(self, key: str) -> tuple[str, int, str]:
        parts = key.removeprefix(self.keys.prefix + "/").split("/", 2)
        ok = len(parts) == 3 and (parts[0], parts[2]) in {("agent", "state"), ("agent", "event"), ("vehicle", "truth")}
        if not ok or not parts[1].isdigit() or not 0 <= int(parts[1]) < self.members:
            raise PeerRefused(f"not a key of the run: {key}")
        return parts[0], int(parts[1]), parts[2]

    @staticmethod
    def _message(role: str, index: int, stream: str, payload: bytes) -> dict:
        if stream == "state":
            try:
                return peer_state(payload, index)
            except PeerRefused as exc:
                raise PeerRefused(f"not a state: {exc}") from None
        msg = json_object(payload)
        if stream == "truth":
            return checked_truth(msg)
        if not (
            isinstance(msg.get("kind"), str)
            and isinstance(msg.get("name"), str)
            and isinstance(msg.get("detail"), dict)
        ):
            raise PeerRefused("not an event: it needs kind and name as strings and detail as an object")
        return msg


def checked_truth(msg: dict) -> dict:
    """A ``vehicle/<i>/truth`` message: finite position and velocity (3 each) within bounds,
    ``on_ground`` a boolean, the refusal counts integers. ``PeerRefused`` otherwise."""
    for name, bound in (("position", MAX_POSITION_M), ("velocity", MAX_VELOCITY_MPS)):
        v = msg.get(name)
        if not (isinstance(v, list) and len(v) == 3 and all(within(x, bound) for x in v)):
            raise PeerRefused(f"not a truth: {name} {v!r} is not three finite numbers within {bound:g}")
    if not isinstance(msg.get("on_ground"), bool):
        raise PeerRefused("not a truth: on_ground is not a boolean")
    if not all(isinstance(msg.get(k), int) and not isinstance(msg.get(k), bool) for k in TRUTH_COUNTS):
        raise PeerRefused("not a truth: its refusal counts are not integers")
    return msg
