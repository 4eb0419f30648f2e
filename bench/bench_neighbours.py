"""The cost of agents exchanging their states peer to peer on the wall clock (issue 14).

N processes (50 by default) stand in for N agents: each publishes a state message of the real
size on ``agent/<i>/state`` at the decision rate and subscribes to ``agent/*/state``, as
``AgentHost`` does on the wall clock. Two topologies are measured in the same run:

- ``router``: clients of one router (two hops): what the agents of emulated vehicles use, in
  lockstep and on the wall clock (the baseline);
- ``peers``: Zenoh peers introduced by one router, then linked directly (one hop, a full mesh):
  what the agents of autopilots use, and every agent in the field.

Each process publishes the same number of messages from a common start time and counts what it
received from every other; reported: messages lost, the age of a state when it arrives (p50,
p99: publication to the subscriber's callback, same host clock), and CPU: the processes' CPU
time over the wall time of the exchange, as a share of the machine (100 % = every core busy).

    python bench/bench_neighbours.py [--agents 10 50] [--seconds 20] [--hz 10]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from contracts import bus
from contracts.messages import canonical_json
from harness.run.ports import free_port

SETTLE_S = 8.0
"""Time for every process to start and (as peers) to link up before the first message."""
DRAIN_S = 2.0


def state(i: int, seq: int, sent_ns: int) -> bytes:
    """A message the size of a real AgentState (with a ``heard`` of two), carrying its send time."""
    return canonical_json(
        {
            "t_ns": sent_ns,
            "id": i,
            "position": [12.345678, -23.456789],
            "velocity": [1.2345678, -0.9876543],
            "altitude_m": 10.012345,
            "remaining_m": 34.567891,
            "phase": "flying",
            "command": [1.5, -1.25],
            "tick_ns": seq,
            "heard": [[1, 123456789012], [2, 123456789013]],
        }
    )


def worker(i: int, n: int, endpoint: str, peer: bool, start_ns: int, count: int, hz: float, out: Path) -> None:
    """Agent i of n: publish ``count`` states at ``hz`` from ``start_ns``; record every arrival."""
    arrivals: list[tuple[int, bytes]] = []
    """(arrival ns, payload): the callback only keeps them, as an agent's inbox does."""

    def on_sample(sample) -> None:  # noqa: ANN001 - a Zenoh sample
        arrivals.append((time.time_ns(), sample.payload.to_bytes()))

    with bus.open_session(endpoint, listen="tcp/127.0.0.1:0" if peer else "") as session:
        keys = bus.Keys("bench")
        session.declare_subscriber(keys.agent("*", "state"), on_sample)
        pub = bus.Publisher(session, keys.agent(i, "state"))
        cpu0 = time.process_time()
        time.sleep(max(0.0, (start_ns - time.time_ns()) / 1e9))
        t0 = time.process_time()
        for seq in range(count):
            due = start_ns + int((seq + i / n) * 1e9 / hz)  # agents decide at their own phases
            time.sleep(max(0.0, (due - time.time_ns()) / 1e9))
            pub.put(seq, state(i, seq, time.time_ns()))
        time.sleep(DRAIN_S)
        cpu = time.process_time() - t0
    received, ages = 0, []
    for arrived_ns, payload in arrivals:
        msg = json.loads(payload)
        if msg["id"] != i:  # its own are not neighbours
            received += 1
            ages.append(arrived_ns - msg["t_ns"])
    out.write_text(json.dumps({"received": received, "ages": ages, "cpu_s": cpu, "setup_cpu_s": t0 - cpu0}))


def measure(n: int, seconds: float, hz: float, peer: bool) -> dict:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    count = int(seconds * hz)
    with tempfile.TemporaryDirectory() as tmp, bus.open_session(endpoint, router=True):
        start_ns = time.time_ns() + int(SETTLE_S * 1e9)
        usage0 = resource.getrusage(resource.RUSAGE_SELF)
        procs = [
            subprocess.Popen(
                [sys.executable, __file__, "--worker", str(i), str(n), endpoint, str(int(peer)), str(start_ns)]
                + [str(count), str(hz), f"{tmp}/{i}.json"]
            )
            for i in range(n)
        ]
        for p in procs:
            p.wait()
        usage1 = resource.getrusage(resource.RUSAGE_SELF)
        results = [json.loads(Path(f"{tmp}/{i}.json").read_text()) for i in range(n)]
    ages = np.concatenate([np.asarray(r["ages"], dtype=np.int64) for r in results]) / 1e6
    expected = n * (n - 1) * count
    wall = seconds + DRAIN_S
    router_cpu = (usage1.ru_utime + usage1.ru_stime) - (usage0.ru_utime + usage0.ru_stime)
    workers_cpu = sum(r["cpu_s"] for r in results)
    return {
        "topology": "peers" if peer else "router",
        "messages": expected,
        "lost": expected - sum(r["received"] for r in results),
        "age_p50_ms": float(np.percentile(ages, 50)),
        "age_p99_ms": float(np.percentile(ages, 99)),
        "cpu_percent": 100.0 * (workers_cpu + router_cpu) / wall / os.cpu_count(),
        "router_cpu_s": router_cpu,
    }


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--worker":
        i, n, endpoint, peer, start_ns, count, hz, out = sys.argv[2:]
        worker(int(i), int(n), endpoint, peer == "1", int(start_ns), int(count), float(hz), Path(out))
        return
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--agents", type=int, nargs="+", default=[10, 50])
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--hz", type=float, default=10.0)
    args = parser.parse_args()
    for n in args.agents:
        rows = [measure(n, args.seconds, args.hz, peer) for peer in (False, True)]
        print(f"{n} agents, {args.hz:g} Hz, {args.seconds:g} s, {os.cpu_count()} cores")
        for r in rows:
            print(
                f"  {r['topology']:6s}: {r['messages']} deliveries, lost {r['lost']}, age p50 "
                f"{r['age_p50_ms']:.2f} ms p99 {r['age_p99_ms']:.2f} ms, CPU {r['cpu_percent']:.0f} % of the machine"
            )
        base, peers = rows
        print(
            f"  peers / router: age p99 x{peers['age_p99_ms'] / base['age_p99_ms']:.2f}, "
            f"CPU x{peers['cpu_percent'] / base['cpu_percent']:.2f}",
            flush=True,
        )


if __name__ == "__main__":
    main()
