"""CPU a vehicle process uses per simulated second, at its default rates.

Two figures:

1. **The process on the wall clock**, from the kernel's own run-time accounting
   (``/proc/PID/schedstat``, nanoseconds; ``utime`` is tick-sampled and overcharges processes
   that wake on timers). One ``python -m vehicles`` is measured disarmed on the ground, hovering
   armed, and flying OFFBOARD while a client streams 20 Hz velocity setpoints (MAVSDK's rate).
   Baseline in the same run, measured the same way: a process with the same imports (numpy,
   scipy, pymavlink) that only wakes at the vehicle's 10 Hz and sends one heartbeat a wake. The
   difference is what the vehicle's own work costs; the baseline is what any such process pays
   to wake up on this machine.
2. **Compute per simulated second** with no waiting: one ``Vehicle`` stepped by a manual clock
   while flying OFFBOARD with 20 Hz setpoints (what lockstep will cost); it includes encoding the
   setpoints on the client side. Best of 9 windows (noise only ever adds).

Each wall-clock figure is the median of ``--rounds`` rounds.

    python bench/bench_vehicle_cpu.py [--seconds 5] [--rounds 3]
"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
import textwrap
import time
from collections.abc import Callable

from harness.ground.gcs import GroundStation, M, vehicle_process
from harness.run.supervise import stop_process

BUDGET_MS = 10.0
BASELINE = textwrap.dedent("""
    import socket, time
    import numpy, scipy.linalg
    from pymavlink.dialects.v20 import common as m
    mav = m.MAVLink(None, 1, 1)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    t, k = time.monotonic(), 0
    try:
        while True:
            k += 1
            time.sleep(max(0.0, t + k * 0.1 - time.monotonic()))
            s.sendto(mav.heartbeat_encode(2, 12, 0, 0, 0).pack(mav), ("127.0.0.1", 9))
    except KeyboardInterrupt:
        pass
""")


def run_ns(pid: int) -> int:
    """Nanoseconds ``pid`` has run on a CPU (all its threads)."""
    with open(f"/proc/{pid}/schedstat") as f:
        return int(f.read().split()[0])


def ms_per_second(pid: int, seconds: float, during: Callable[[float], None] | None = None) -> float:
    c0, t0 = run_ns(pid), time.monotonic()
    if during is None:
        time.sleep(seconds)
    else:
        during(t0 + seconds)
    return (run_ns(pid) - c0) / 1e6 / (time.monotonic() - t0)


def stream_setpoints(gcs: GroundStation) -> Callable[[float], None]:
    def during(end: float) -> None:
        k, start = 0, time.monotonic()
        while time.monotonic() < end:
            gcs.velocity(3.0 * math.sin(k / 40), 3.0 * math.cos(k / 40), 0.0, mask=2503)
            k += 1
            deadline = start + k * 0.05
            while (left := deadline - time.monotonic()) > 0:
                gcs.recv(left)

    return during


def vehicle_round(seconds: float) -> tuple[float, float, float]:
    """(disarmed, hovering, offboard) ms per second of one vehicle process."""
    with vehicle_process() as (proc, gcs):
        gcs.wait("SYS_STATUS", 30, lambda m: m.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK)
        idle = ms_per_second(proc.pid, seconds)
        gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, attempts=3)
        gcs.command(M.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 7), attempts=3)
        gcs.wait("EXTENDED_SYS_STATE", 30, lambda m: m.landed_state == M.MAV_LANDED_STATE_IN_AIR)
        hover = ms_per_second(proc.pid, seconds)
        gcs.velocity(0, 0, 0, mask=2503)
        gcs.set_mode_px4(6)
        offboard = ms_per_second(proc.pid, seconds, stream_setpoints(gcs))
        return idle, hover, offboard


def baseline_round(seconds: float) -> float:
    proc = subprocess.Popen([sys.executable, "-c", BASELINE], start_new_session=True)
    try:
        time.sleep(2.0)  # imports done
        return ms_per_second(proc.pid, seconds)
    finally:
        stop_process(proc)


def compute_only(seconds: float, repeats: int = 9) -> float:
    sys.path.insert(0, ".")
    from tests.sim import SimVehicle

    sim = SimVehicle("px4")
    sim.enter_offboard()
    best, k = math.inf, 0
    for _ in range(repeats):
        t0 = time.process_time()
        for _ in range(int(seconds * 20)):
            sim.velocity(3.0 * math.sin(k / 40), 3.0 * math.cos(k / 40), 0.0, mask=2503)
            k += 1
            sim.sent.clear()
            sim.run(0.05)
        best = min(best, time.process_time() - t0)
    sim.close()
    return 1000.0 * best / seconds


def median(values: list[float]) -> float:
    return sorted(values)[len(values) // 2]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    rounds = [(vehicle_round(args.seconds), baseline_round(args.seconds)) for _ in range(args.rounds)]
    idle, hover, offboard = (median([r[0][i] for r in rounds]) for i in range(3))
    base = median([r[1] for r in rounds])
    lockstep = compute_only(5.0)
    print(f"vehicle process, ms of CPU per simulated second (median of {args.rounds} rounds of {args.seconds:g} s):")
    for name, value in (
        ("disarmed on the ground", idle),
        ("hovering armed", hover),
        ("OFFBOARD, 20 Hz setpoints", offboard),
    ):
        print(
            f"  {name:28s} {value:6.2f}   ratio to baseline {value / max(base, 1e-9):5.2f}x   "
            f"above baseline {max(0.0, value - base):6.2f}"
        )
    print(f"  baseline: 10 Hz wake-ups      {base:6.2f}")
    print(f"compute only (manual clock, OFFBOARD, 20 Hz setpoints): {lockstep:.2f} ms per simulated second")
    print(
        f"budget {BUDGET_MS:.0f} ms: flying process {offboard / BUDGET_MS:.2f}x of it, "
        f"compute only {lockstep / BUDGET_MS:.2f}x of it"
    )


if __name__ == "__main__":
    main()
