"""From a neighbour's state to a setpoint at the vehicle, on the wall clock (issue 14).

One agent process (``python -m agents --realtime``, the bundled policy) flies one emulated
vehicle; a UDP relay in this process sits on their link and timestamps each datagram; a
neighbour (this process, a Zenoh peer) publishes its state at 10 Hz within range. Reported:

- **decision**: a telemetry datagram with LOCAL_POSITION_NED leaving the relay for the agent, to
  the setpoint it answers with arriving at the relay (receive, observe, policy, limits, send);
- **neighbour age**: how old the newest neighbour state was when a decision used it (its
  ``heard`` against its own ``t_ns``): bus delivery plus the wait for the next telemetry;
- the **floor** (baseline, same run): a bare Python echo process on the same relay, answering
  each datagram at once: what two Python hops on loopback cost without any agent work.

    python bench/bench_latency.py [--seconds 20]
"""

from __future__ import annotations

import argparse
import json
import select
import socket
import subprocess
import sys
import threading
import time

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from contracts import bus
from contracts.messages import canonical_json
from harness.run.ports import free_port, free_udp_port

ECHO = """
import socket, sys
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.bind(("127.0.0.1", int(sys.argv[1])))
while True:
    data, peer = s.recvfrom(65535); s.sendto(data, peer)
"""


LOCAL_POSITION_NED = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED
SET_POSITION_TARGET = mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED


def message_ids(data: bytes) -> set[int]:
    """The message ids of the MAVLink 2 frames of a datagram, from their headers alone (the relay
    must not spend the agent's time parsing): magic, length, flags, ..., a 3-byte id at 7."""
    ids, at = set(), 0
    while at + 12 <= len(data) and data[at] == 0xFD:
        ids.add(data[at + 7] | data[at + 8] << 8 | data[at + 9] << 16)
        at += 12 + data[at + 1] + (13 if data[at + 2] & 1 else 0)
    return ids


class Relay:
    """Between a vehicle (``vehicle_port``) and an agent (``agent_port``): datagrams from the
    vehicle arrive on ``to_agent`` and go on to the agent; the agent's arrive on ``to_vehicle``
    and go on to the vehicle. Latency: telemetry out -> the next setpoint in."""

    def __init__(self, vehicle_port: int, agent_port: int) -> None:
        self.to_agent, self.to_vehicle = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2))
        self.to_agent.bind(("127.0.0.1", 0))
        self.to_vehicle.bind(("127.0.0.1", 0))
        self.vehicle, self.agent = ("127.0.0.1", vehicle_port), ("127.0.0.1", agent_port)
        self.latencies_ns: list[int] = []
        self.stop = threading.Event()
        self._telemetry_ns: int | None = None

    def port(self, sock: socket.socket) -> int:
        return sock.getsockname()[1]

    def run(self, marker: bytes | None = None) -> None:
        """Relay until ``stop``; with ``marker`` (the floor), any datagram is telemetry and any
        answer a setpoint."""
        while not self.stop.is_set():
            ready, _, _ = select.select([self.to_agent, self.to_vehicle], [], [], 0.2)
            for sock in ready:
                data, peer = sock.recvfrom(65535)
                now = time.monotonic_ns()
                if sock is self.to_agent and peer == self.vehicle:
                    self.to_vehicle.sendto(data, self.agent)
                    sent = time.monotonic_ns()
                    if marker is not None or LOCAL_POSITION_NED in message_ids(data):
                        self._telemetry_ns = sent
                elif sock is self.to_vehicle and peer == self.agent:
                    self.to_agent.sendto(data, self.vehicle)
                    setpoint = marker is not None or SET_POSITION_TARGET in message_ids(data)
                    if setpoint and self._telemetry_ns is not None:
                        self.latencies_ns.append(now - self._telemetry_ns)
                        self._telemetry_ns = None
                # else: each end also answers whoever talked to it; that is not relayed twice


def floor(seconds: float) -> np.ndarray:
    """The relay against an echo process: datagrams of a telemetry's size at 10 Hz."""
    port = free_udp_port()
    echo = subprocess.Popen([sys.executable, "-c", ECHO, str(port)])
    relay = Relay(vehicle_port=0, agent_port=port)
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    relay.vehicle = vehicle.getsockname()
    relay.agent = ("127.0.0.1", port)
    thread = threading.Thread(target=relay.run, args=(b"any",), daemon=True)
    thread.start()
    try:
        time.sleep(0.5)
        for _ in range(int(seconds * 10)):
            vehicle.sendto(b"x" * 200, ("127.0.0.1", relay.port(relay.to_agent)))
            time.sleep(0.1)
    finally:
        relay.stop.set()
        thread.join()
        echo.kill()
        echo.wait()
    return np.asarray(relay.latencies_ns) / 1e6


def agent_path(seconds: float) -> tuple[np.ndarray, np.ndarray]:
    """The agent process flying an emulated vehicle through the relay, a neighbour on the bus."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    vehicle_port, agent_port = free_udp_port(), free_udp_port()
    relay = Relay(vehicle_port, agent_port)
    thread = threading.Thread(target=relay.run, daemon=True)
    thread.start()
    with bus.open_session(endpoint, router=True) as session:
        keys = bus.Keys("latency")
        states = bus.Inbox(session, keys.agent(0, "state"))
        neighbour = bus.Publisher(session, keys.agent(1, "state"))
        procs = [
            subprocess.Popen(
                [sys.executable, "-m", "vehicles", f"--bind=127.0.0.1:{vehicle_port}"]
                + [f"--target=127.0.0.1:{relay.port(relay.to_agent)}"],
                stderr=subprocess.DEVNULL,
            ),
            subprocess.Popen(
                [sys.executable, "-m", "agents", "--realtime", f"--bus={endpoint}", "--run=latency"]
                + [f"--bind=127.0.0.1:{agent_port}", f"--vehicle=127.0.0.1:{relay.port(relay.to_vehicle)}"]
                + ["--target=60.0,0.0", "--max-speed=2", "--altitude=3", "--observation-range=50"],
                stderr=subprocess.DEVNULL,
            ),
        ]
        ages: list[float] = []
        try:
            flying_at = None
            deadline = time.monotonic() + 120.0
            while time.monotonic() < deadline and (flying_at is None or time.monotonic() < flying_at + seconds):
                neighbour.put(0, canonical_json(neighbour_state(time.time_ns())))
                for r in [*_get(states, 0.1), *states.drain()]:
                    s = json.loads(r.payload)
                    if s["phase"] == "flying" and flying_at is None:
                        flying_at, relay.latencies_ns[:] = time.monotonic(), []
                    ages += [(s["t_ns"] - t) / 1e6 for _, t in s.get("heard", [])] if flying_at else []
        finally:
            for p in procs:
                p.terminate()
                p.wait(10)
            relay.stop.set()
            thread.join()
    return np.asarray(relay.latencies_ns) / 1e6, np.asarray(ages)


def neighbour_state(t_ns: int) -> dict:
    return {
        "t_ns": t_ns,
        "id": 1,
        "position": [3.0, 3.0],
        "velocity": [1.0, 0.0],
        "altitude_m": 3.0,
        "remaining_m": 50.0,
        "phase": "flying",
        "command": [1.0, 0.0],
        "tick_ns": -1,
    }


def _get(inbox: bus.Inbox, timeout_s: float) -> list[bus.Received]:
    try:
        return [inbox.get(timeout_s)]
    except bus.BusTimeout:
        return []


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=20.0)
    args = parser.parse_args()
    base = floor(args.seconds)
    decision, ages = agent_path(args.seconds)

    def row(name: str, x: np.ndarray) -> str:
        return f"  {name:15s} n={len(x):4d}  p50 {np.percentile(x, 50):6.2f} ms  p99 {np.percentile(x, 99):6.2f} ms"

    print(f"wall clock, loopback, {args.seconds:g} s of flight")
    print(row("floor (echo)", base))
    print(row("decision", decision))
    print(row("neighbour age", ages))
    print(
        f"  decision / floor: p50 x{np.percentile(decision, 50) / np.percentile(base, 50):.1f}, "
        f"p99 x{np.percentile(decision, 99) / np.percentile(base, 99):.1f}"
    )


if __name__ == "__main__":
    main()
