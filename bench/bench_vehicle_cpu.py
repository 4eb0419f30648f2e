"""CPU a vehicle process costs per simulated second, at its default rates.

Two figures, because this machine's per-process CPU accounting overcharges processes that
wake on timers (the charge lands on the scheduler tick the wake-up is aligned to):

1. **Taken from other work** (the figure that decides how many vehicles fit): two CPU-bound
   burners (one per core) count iterations alone, then beside ``--vehicles`` vehicle processes
   that hover armed (physics, autopilot and default telemetry running; no client traffic). The
   burners' loss is the vehicles' CPU. Baseline in the same run, measured the same way: the same
   vehicles with numpy's default BLAS thread pool (one thread per core), which is what a numpy
   process gets unless told otherwise. The floor: bare Python processes that only wake at 50 Hz.
2. **Compute per simulated second** with no waiting at all: one ``Vehicle`` stepped by a manual
   clock while flying OFFBOARD with 20 Hz setpoints (what lockstep will cost per vehicle); it
   includes encoding those setpoints on the client side. Best of 9 windows.

    python bench/bench_vehicle_cpu.py [--vehicles 10] [--seconds 5] [--rounds 3]
"""

from __future__ import annotations

import argparse
import math
import multiprocessing as mp
import os
import subprocess
import sys
import textwrap
import time

from harness.gcs import M, GroundStation, free_udp_port
from harness.supervise import stop_process

BUDGET_MS = 10.0
BARE_LOOP = textwrap.dedent("""
    import select, socket, time
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    t, k = time.monotonic(), 0
    try:
        while True:
            k += 1
            select.select([s], [], [], max(0.0, t + k * 0.02 - time.monotonic()))
    except KeyboardInterrupt:
        pass
""")


def _burn(seconds: float, out: mp.Queue) -> None:
    end, n = time.monotonic() + seconds, 0
    while time.monotonic() < end:
        for _ in range(1000):
            n += 1
    out.put(n)


def burn_rate(seconds: float) -> float:
    """Iterations per second of two burners together."""
    q: mp.Queue = mp.Queue()
    procs = [mp.Process(target=_burn, args=(seconds, q)) for _ in range(2)]
    for p in procs:
        p.start()
    total = sum(q.get() for _ in procs)
    for p in procs:
        p.join()
    return total / seconds


def start_hovering(count: int, blas_threads: int | None = None) -> tuple[list[subprocess.Popen], list[GroundStation]]:
    env = dict(os.environ)
    if blas_threads:
        env["OPENBLAS_NUM_THREADS"] = env["OMP_NUM_THREADS"] = str(blas_threads)
    procs, stations = [], []
    for i in range(count):
        gcs_port, vehicle_port = free_udp_port(), free_udp_port()
        procs.append(subprocess.Popen([sys.executable, "-m", "vehicles", "--id", str(i), "--bind",
                                       f"127.0.0.1:{vehicle_port}", "--target", f"127.0.0.1:{gcs_port}"],
                                      stderr=subprocess.DEVNULL, start_new_session=True, env=env))
        stations.append(GroundStation(gcs_port, vehicle_port))
    for i, gcs in enumerate(stations):
        gcs.wait("SYS_STATUS", 30, lambda m: m.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK)
        gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, target=i + 1, attempts=3)
        gcs.command(M.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 7), target=i + 1, attempts=3)
    for gcs in stations:
        gcs.wait("EXTENDED_SYS_STATE", 30, lambda m: m.landed_state == M.MAV_LANDED_STATE_IN_AIR)
    return procs, stations


def cost_per_process_ms(alone: float, beside: float, count: int) -> float:
    return 1000.0 * 2.0 * max(0.0, 1.0 - beside / alone) / count


def hovering_cost(count: int, seconds: float, blas_threads: int | None = None) -> float:
    """ms per second per vehicle: burners alone, then beside ``count`` hovering vehicles."""
    alone = burn_rate(seconds)
    procs, stations = start_hovering(count, blas_threads)
    try:
        return cost_per_process_ms(alone, burn_rate(seconds), count)
    finally:
        for p in procs:
            stop_process(p)
        for g in stations:
            g.close()


def bare_loop_cost(count: int, seconds: float) -> float:
    alone = burn_rate(seconds)
    bare = [subprocess.Popen([sys.executable, "-c", BARE_LOOP], start_new_session=True) for _ in range(count)]
    try:
        time.sleep(1.0)  # let their imports finish
        return cost_per_process_ms(alone, burn_rate(seconds), count)
    finally:
        for p in bare:
            stop_process(p)


def median(values: list[float]) -> float:
    return sorted(values)[len(values) // 2]


def taken_from_other_work(count: int, seconds: float, rounds: int) -> tuple[float, float, float]:
    """Medians over ``rounds`` interleaved rounds (the machine is shared: neighbours come and go)."""
    ours, pool, bare = [], [], []
    for _ in range(rounds):
        ours.append(hovering_cost(count, seconds))
        pool.append(hovering_cost(count, seconds, blas_threads=os.cpu_count() or 2))
        bare.append(bare_loop_cost(count, seconds))
    return median(ours), median(pool), median(bare)


def compute_only(seconds: float, repeats: int = 9) -> float:
    """Best of ``repeats`` windows of ``seconds`` simulated seconds (noise only ever adds)."""
    sys.path.insert(0, ".")
    from tests.sim import SimVehicle

    sim = SimVehicle("px4")
    sim.take_off()
    sim.velocity(0, 0, 0)
    sim.set_mode(6)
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--vehicles", type=int, default=10)
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    vehicle_ms, pool_ms, loop_ms = taken_from_other_work(args.vehicles, args.seconds, args.rounds)
    lockstep_ms = compute_only(5.0)
    print(f"{args.vehicles} hovering vehicle processes: {vehicle_ms:.1f} ms CPU per simulated second each "
          f"(taken from two burners)")
    print(f"baseline, same with numpy's default BLAS thread pool: {pool_ms:.1f} ms each "
          f"(ratio {pool_ms / max(vehicle_ms, 1e-9):.1f}x)")
    print(f"floor, {args.vehicles} bare 50 Hz Python loops: {loop_ms:.1f} ms per second each")
    print(f"compute only (manual clock, OFFBOARD, 20 Hz setpoints): {lockstep_ms:.1f} ms per simulated second")
    print(f"budget {BUDGET_MS:.0f} ms: wall clock {vehicle_ms / BUDGET_MS:.2f}x of it, "
          f"compute only {lockstep_ms / BUDGET_MS:.2f}x of it")


if __name__ == "__main__":
    main()
