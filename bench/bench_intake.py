"""What a tick's MAVLink and JSON cost at the edges: the telemetry a vehicle encodes and its agent
reads, and the agent's tick message.

1. **The telemetry datagram** of one lockstep tick (captured from a real vehicle flying OFFBOARD:
   its several MAVLink 2 frames in one datagram), parsed by the link as it parses every datagram
   (``MavlinkLink._parse``: cut by frame length, each frame decoded) against pymavlink's
   byte-by-byte parser on the same link (``_parse_bytes``, the baseline).
2. **The tick message** with 8 neighbours (``HEARD``): the edge's parser
   (``contracts.messages.parse_json``, orjson) against ``json.loads`` (the baseline), and the
   whole edge (``tick_input``: parsed, then every neighbour's fields checked) against
   ``json.loads`` alone.

3. **The telemetry's encoding**: the same frames encoded by the vehicle's codec
   (``vehicles.mavlink.codec.encode``) against pymavlink's ``pack`` (the baseline).

Microseconds per call, best of ``--repeat`` rounds of ``--number`` calls, the two sides of each
ratio measured in alternate rounds of one process.

    python bench/bench_intake.py [--number 2000] [--repeat 7]
"""

from __future__ import annotations

import argparse
import json
import timeit

import numpy as np
from bench_cold import COMMAND, flying_pair  # the pair the tests fly, flying OFFBOARD

from agents.companion.neighbours import HEARD, tick_input
from contracts.messages import parse_json
from harness.run.medium import tick_message


def telemetry_datagram() -> bytes:
    """One tick's telemetry datagram of a vehicle flying OFFBOARD at 2 m/s."""
    pair = flying_pair()
    try:
        pair.tick(COMMAND)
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


def best_us(a, b, number: int, repeat: int) -> tuple[float, float]:
    """Microseconds per call of ``a`` and ``b``, best of ``repeat`` rounds each, the rounds
    alternating (this VM's speed drifts within a minute: one after the other misleads)."""
    times: tuple[list[float], list[float]] = ([], [])
    for _ in range(repeat):
        for fn, out in zip((a, b), times):
            out.append(timeit.timeit(fn, number=number) / number * 1e6)
    return min(times[0]), min(times[1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--number", type=int, default=2000)
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args()
    from pymavlink.dialects.v20 import common as mavlink

    from vehicles.mavlink import codec
    from vehicles.mavlink.link import MavlinkLink

    data = telemetry_datagram()
    with MavlinkLink(1, 191, ("127.0.0.1", 0), ("127.0.0.1", 9)) as link:
        msgs = link._parse(data)
        frames = len(msgs)
        cut, bytewise = best_us(
            lambda: link._parse(data), lambda: link._sort(link._parse_bytes(data)), args.number, args.repeat
        )
    print(f"telemetry datagram ({len(data)} bytes, {frames} frames): cut by length {cut:.1f} us, ", end="")
    print(f"pymavlink byte parser {bytewise:.1f} us (baseline): x{bytewise / cut:.2f} faster")
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    ours, theirs = best_us(
        lambda: [codec.encode(m, mav) for m in msgs], lambda: [m.pack(mav) for m in msgs], args.number, args.repeat
    )
    print(f"telemetry encoded ({frames} frames): vehicles.codec {ours:.1f} us, ", end="")
    print(f"pymavlink pack {theirs:.1f} us (baseline): x{theirs / ours:.2f} faster")
    payload = tick_payload()
    parsed, decoded = best_us(lambda: parse_json(payload), lambda: json.loads(payload), args.number, args.repeat)
    print(f"tick message ({len(payload)} bytes, {HEARD} neighbours): parse_json {parsed:.1f} us, ", end="")
    print(f"json.loads {decoded:.1f} us (baseline): x{decoded / parsed:.2f} faster")
    checked, decoded = best_us(lambda: tick_input(payload), lambda: json.loads(payload), args.number, args.repeat)
    print(f"  parsed and checked (tick_input) {checked:.1f} us: x{decoded / checked:.2f} of json.loads alone")


if __name__ == "__main__":
    main()
