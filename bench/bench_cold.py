"""What a lockstep tick of one vehicle and its companion costs hot, cold, and in 50 processes.

Three figures of the same work: a real ``Vehicle`` (PX4 persona, flying OFFBOARD at 2 m/s) and a
real ``Companion`` on loopback UDP, stepped as a vehicle process and an agent process step them
in lockstep (``tests/test_agents.py``'s ``LockstepPair``), CPU time per tick:

1. **hot**: one pair ticked back to back in this process (the baseline);
2. **cold**: the same pair, with 64 MiB of other memory read between its halves, as when 100
   processes share two cores and each finds its caches filled by the others;
3. **50 processes**: ``--processes`` processes, each with its own pair, ticked in rounds by this
   process over UDP (one datagram to each, one answer from each), as the harness's clock ticks
   the agents: the children's CPU time per pair and tick (from ``/proc``).

No Zenoh, no policy, no JSON, no harness or recorder: the floor of a run with a process per
vehicle and per agent. Ratios to the hot figure say what being one of many processes costs.

    python bench/bench_cold.py [--ticks 300] [--processes 50] [--rounds 200]
"""

from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from test_agents import LockstepPair  # noqa: E402  (the pair the tests fly)

from agents.companion.autopilot_link import Phase  # noqa: E402

COMMAND = np.array([2.0, 0.0])


def flying_pair() -> LockstepPair:
    pair = LockstepPair("px4")
    pair.run_until(Phase.FLYING)
    return pair


def _vehicle_half(pair: LockstepPair) -> float:
    t0 = time.thread_time()
    assert pair.vehicle.link.receive_one(pair.vehicle.handle, 2.0), "no agent datagram"
    pair.rounds.advance()
    pair.vehicle.link.flush(always=True)
    return time.thread_time() - t0


def in_process(ticks: int) -> dict[str, tuple[float, float]]:
    """Milliseconds per tick, (companion, vehicle), hot and cold, best of three passes each."""
    pair = flying_pair()
    junk = np.ones((64 << 20) // 8)
    out: dict[str, tuple[float, float]] = {}
    try:
        for name, disturb in (("hot", False), ("cold", True)):
            passes = []
            for _ in range(3):
                companion = vehicle = 0.0
                for _ in range(ticks):
                    if disturb:
                        junk.sum()
                    t0 = time.thread_time()
                    assert pair.link.receive_one(pair.companion.ingest, 2.0)
                    for msg in pair.companion.step(pair.rounds.now_ns, COMMAND):
                        pair.link.send(msg)
                    pair.link.flush(always=True)
                    companion += time.thread_time() - t0
                    if disturb:
                        junk.sum()
                    vehicle += _vehicle_half(pair)
                passes.append((companion / ticks * 1e3, vehicle / ticks * 1e3))
            out[name] = min(passes, key=sum)
    finally:
        pair.close()
    return out


def child(hub_port: int) -> None:
    """One process of the many: a pair, ticked once per datagram from the hub."""
    pair = flying_pair()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.sendto(str(sock.getsockname()[1]).encode(), ("127.0.0.1", hub_port))
    try:
        while sock.recv(16) == b"t":
            pair.tick(COMMAND)
            sock.sendto(b"k", ("127.0.0.1", hub_port))
    finally:
        pair.close()


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def many(processes: int, rounds: int) -> tuple[float, float]:
    """The children's CPU ms per pair and tick, and rounds per second."""
    hub = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    hub.bind(("127.0.0.1", 0))
    port = hub.getsockname()[1]
    procs, addrs = [], []
    try:
        for _ in range(processes):  # one at a time: each picks its free ports alone
            procs.append(subprocess.Popen([sys.executable, __file__, "--child", str(port)]))
            addrs.append(("127.0.0.1", int(hub.recv(16))))

        def round_() -> None:
            for a in addrs:
                hub.sendto(b"t", a)
            for _ in addrs:
                hub.recv(16)

        for _ in range(20):
            round_()
        cpu0, wall0 = sum(_cpu_s(p.pid) for p in procs), time.monotonic()
        for _ in range(rounds):
            round_()
        cpu1, wall1 = sum(_cpu_s(p.pid) for p in procs), time.monotonic()
    finally:
        for a in addrs:
            hub.sendto(b"q", a)
        for p in procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
    return (cpu1 - cpu0) / rounds / processes * 1e3, rounds / (wall1 - wall0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=300, help="ticks per in-process pass")
    parser.add_argument("--processes", type=int, default=50)
    parser.add_argument("--rounds", type=int, default=200)
    parser.add_argument("--child", type=int, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child is not None:
        child(args.child)
        return
    figures = in_process(args.ticks)
    hot = sum(figures["hot"])
    for name, (companion, vehicle) in figures.items():
        ratio = (companion + vehicle) / hot
        print(f"{name:>5}: companion {companion:.3f} ms + vehicle {vehicle:.3f} ms per tick (x{ratio:.2f} of hot)")
    per_pair, rate = many(args.processes, args.rounds)
    print(
        f"{args.processes} processes: {per_pair:.3f} ms per pair and tick (x{per_pair / hot:.2f} of hot), "
        f"{rate:.1f} rounds/s = {rate / 10:.2f}x real time at 10 Hz with nothing else"
    )


if __name__ == "__main__":
    main()
