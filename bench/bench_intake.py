"""What reading a tick's input costs an agent: its vehicle's telemetry datagram and its tick message.

1. **The telemetry datagram** of one lockstep tick (captured from a real vehicle flying OFFBOARD:
   its several MAVLink 2 frames in one datagram), parsed by the link as it parses every datagram
   (``MavlinkLink._parse``: cut by frame length, each frame decoded) against pymavlink's
   byte-by-byte parser on the same link (``_parse_bytes``, the baseline).
2. **The tick message** with 8 neighbours (``HEARD``), decoded and checked at the agent's edge
   (``tick_input``: every neighbour's fields) against ``json.loads`` of it alone (the baseline:
   what the check adds to decoding).

Microseconds per call, best of ``--repeat`` rounds of ``--number`` calls, each side of a ratio
measured in the same process, one after the other.

    python bench/bench_intake.py [--number 2000] [--repeat 7]
"""

from __future__ import annotations

import argparse
import json
import sys
import timeit
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from test_agents import LockstepPair  # noqa: E402  (the pair the tests fly)

from agents.companion import Phase  # noqa: E402
from agents.neighbours import HEARD, tick_input  # noqa: E402
from harness.run import tick_message  # noqa: E402


def telemetry_datagram() -> bytes:
    """One tick's telemetry datagram of a vehicle flying OFFBOARD at 2 m/s."""
    pair = LockstepPair("px4")
    try:
        pair.run_until(Phase.FLYING)
        pair.tick(np.array([2.0, 0.0]))
        ready = pair.link.socket
        ready.setblocking(True)
        data = ready.recv(65535)
    finally:
        pair.close()
    return data


def tick_payload() -> bytes:
    """A tick message with ``HEARD`` neighbours' states as agents publish them."""
    states = []
    for j in range(1, HEARD + 1):
        state = {"id": j, "t_ns": 0, "position": [3.0 * j + 0.123456789, 1.5], "velocity": [1.25, -0.5]}
        state |= {"altitude_m": 10.0, "remaining_m": 30.5, "phase": "flying", "command": [1.0, 0.0], "tick_ns": 0}
        states.append(json.dumps(state, sort_keys=True, separators=(",", ":")).encode())
    return tick_message(100_000_000, 1, np.array([40.0, 0.0]), [], states)


def best_us(fn, number: int, repeat: int) -> float:
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--number", type=int, default=2000)
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args()
    from vehicles.link import MavlinkLink

    data = telemetry_datagram()
    with MavlinkLink(1, 191, ("127.0.0.1", 0), ("127.0.0.1", 9)) as link:
        frames = len(link._parse(data))
        cut = best_us(lambda: link._parse(data), args.number, args.repeat)
        bytewise = best_us(lambda: link._sort(link._parse_bytes(data)), args.number, args.repeat)
    print(f"telemetry datagram ({len(data)} bytes, {frames} frames): cut by length {cut:.1f} us, ", end="")
    print(f"pymavlink byte parser {bytewise:.1f} us (baseline): x{bytewise / cut:.2f} faster")
    payload = tick_payload()
    checked = best_us(lambda: tick_input(payload), args.number, args.repeat)
    decoded = best_us(lambda: json.loads(payload), args.number, args.repeat)
    print(f"tick message ({len(payload)} bytes, {HEARD} neighbours): decoded and checked {checked:.1f} us, ", end="")
    print(f"json.loads alone {decoded:.1f} us (baseline): the check adds x{checked / decoded - 1:.2f}")


if __name__ == "__main__":
    main()
