"""Lockstep real-time factor of whole runs: vehicles, agents, recorder and harness as processes.

For 3, 10 and 50 vehicles (the bundled ``training``, ``line_10`` and ``swarm_50`` scenarios,
cut to ``--duration`` simulated seconds) it runs ``swarm run`` with one process per vehicle and
per agent (``--group 1``) and with process groups (``--group K``, and ``auto``, the default:
K = vehicles / cores); for 100, 200 and 250, ``swarm_50`` with more vehicles, grouped by 25 and
auto (250: auto only). It prints the real-time
factor of the tick loop, the messages per simulated second in the recording, the CPU the
run's processes used per simulated second, how many messages the recorder lost (its
sequence-number count: 0 expected), and the run's peak resident memory (every process, sampled
each second) per vehicle.

Baseline, measured in the same run: the bare tick handshake on the same bus with the same
number of client processes and no work at all (the harness publishes one tick message per
client, each client answers): the floor that the transport and the wake-ups alone impose. The
ratio says how close a run gets to that floor.

    python bench/bench_run.py [--duration 30] [--sizes 3,10,50]
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from mcap.reader import make_reader

CASES = {3: ("training", ("1", "3")), 10: ("line_10", ("1", "5")), 50: ("swarm_50", ("1", "25", "auto"))}
"""Vehicles -> (bundled scenario, ``--group`` values to run)."""
LARGE = {
    100: (("25", "auto"), 200.0, 60.0),
    200: (("25", "auto"), 300.0, 80.0),
    250: (("auto",), 340.0, 90.0),
}
"""Vehicles -> (``--group`` values, environment side m, grid centres' distance from the middle m):
``swarm_50`` with more vehicles (``large_scenario``), grouped only (a process each would be
200 to 500 processes on 2 cores). 250 is near the most a scenario may have, 253: every vehicle
has a MAVLink system id of its own (``agents/scenario/fleets.py``), and there are 254."""


def large_scenario(count: int, workdir: Path) -> tuple[str, tuple[str, ...]]:
    """``swarm_50``'s grid-to-grid flight with ``count`` vehicles, written to ``workdir``."""
    from importlib.resources import files

    groups, side, centre = LARGE[count]
    text = (files("harness.scenarios") / "swarm_50.toml").read_text()
    for old, new in (
        ('name = "swarm_50"', f'name = "swarm_{count}"'),
        ("count = 50", f"count = {count}"),
        ("size_m = [200.0, 200.0]", f"size_m = [{side}, {side}]"),
        ("center = [-60.0, 0.0]", f"center = [{-centre}, 0.0]"),
        ("center = [60.0, 0.0]", f"center = [{centre}, 0.0]"),
    ):
        assert old in text, old
        text = text.replace(old, new)
    path = workdir / f"swarm_{count}.toml"
    path.write_text(text)
    return str(path), groups


BASELINE_TICKS = 200


def run_case(scenario: str, group: str, duration: float, workdir: Path) -> dict:
    out = workdir / f"{Path(scenario).stem}_g{group}.mcap"
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    argv = [sys.executable, "-m", "harness.cli", "run", scenario, "--duration", str(duration), "--group", group]
    argv += ["--out", str(out), "--summary", str(out.with_suffix(".json")), "--quiet"]
    with tempfile.TemporaryFile("w+") as err:
        proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=err, text=True)
        peak_mib = 0.0
        while proc.poll() is None:
            peak_mib = max(peak_mib, tree_rss_mib(proc.pid))
            time.sleep(1.0)
        err.seek(0)
        stderr = err.read()
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"{scenario} --group {group} failed:\n{stderr}")
    summary = json.loads(out.with_suffix(".json").read_text())
    with open(out, "rb") as f:
        reader = make_reader(f)
        count = reader.get_summary().statistics.message_count
        recorder = next((m.metadata for m in reader.iter_metadata() if m.name == "recorder"), {})
    sim_s = summary["simulated_s"]
    cpu_s = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    return {
        "rtf": summary["real_time_factor"],
        "messages_per_sim_s": count / sim_s,
        "cpu_per_sim_s": cpu_s / sim_s,
        "success": summary["success"],
        "sim_s": sim_s,
        "lost": int(recorder.get("lost", -1)),
        "group": int(summary["grouping"]["size"]),
        "peak_mib": peak_mib,
    }


def tree_rss_mib(root: int) -> float:
    """The resident memory of ``root`` and all its descendants, MiB (from /proc)."""
    from bench_soak import _children, _rss_mib

    return sum(_rss_mib(pid) for pid in (root, *_children(root)))


def baseline_ticks_per_s(clients: int) -> float:
    """The bare handshake: ticks per second with ``clients`` client processes doing nothing."""
    child = (
        "import sys; from contracts import bus\n"
        "ep, i = sys.argv[1], int(sys.argv[2]); keys = bus.Keys('bench')\n"
        "with bus.open_session(ep) as s:\n"
        "    inbox = bus.Inbox(s, keys.agent(i, 'tick')); out = bus.Publisher(s, keys.agent(i, 'state'))\n"
        "    token = bus.declare_alive(s, keys, 'agent', i)\n"
        "    while (r := inbox.get()).payload != b'stop':\n"
        "        out.put(r.time_ns, b'{}')\n"
    )
    from contracts import bus
    from harness.run.ports import free_port

    endpoint, keys = f"tcp/127.0.0.1:{free_port()}", bus.Keys("bench")
    with bus.open_session(endpoint, router=True) as session:
        acks, presence = bus.Inbox(session, keys.agent("*", "state")), bus.Presence(session, keys)
        procs = [subprocess.Popen([sys.executable, "-c", child, endpoint, str(i)]) for i in range(clients)]
        try:
            while len(presence.alive) < clients:
                presence.update(30.0)
            ticks = [bus.Publisher(session, keys.agent(i, "tick")) for i in range(clients)]
            t0 = time.perf_counter()
            for k in range(BASELINE_TICKS):
                for p in ticks:
                    p.put(k, b"{}")
                for _ in range(clients):
                    acks.get(30.0)
            rate = BASELINE_TICKS / (time.perf_counter() - t0)
            for p in ticks:
                p.put(0, b"stop")
        finally:
            for p in procs:
                p.wait(timeout=30)
    return rate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=30.0, help="simulated seconds per run")
    parser.add_argument("--sizes", default="3,10,50", help="vehicle counts, from 3, 10, 50, 100, 200, 250")
    args = parser.parse_args()
    print(
        f"{'vehicles':>8} {'group':>10} {'processes':>9} {'RTF':>6} {'floor RTF':>9} {'ratio':>6} "
        f"{'msg/sim-s':>9} {'CPU s/sim-s':>11} {'lost':>5} {'MiB/vehicle':>11}  success"
    )
    with tempfile.TemporaryDirectory() as tmp:
        for n in (int(x) for x in args.sizes.split(",")):
            scenario, groups = CASES[n] if n in CASES else large_scenario(n, Path(tmp))
            for group in groups:
                r = run_case(scenario, group, args.duration, Path(tmp))
                processes = 2 * -(-n // r["group"]) + 2
                floor = baseline_ticks_per_s(processes - 2) * 0.1  # ticks/s x 0.1 s per tick
                label = f"{r['group']}" + (" (auto)" if group == "auto" else "")
                print(
                    f"{n:>8} {label:>10} {processes:>9} {r['rtf']:>5.1f}x {floor:>8.1f}x {r['rtf'] / floor:>6.2f} "
                    f"{r['messages_per_sim_s']:>9.0f} {r['cpu_per_sim_s']:>11.3f} {r['lost']:>5} "
                    f"{r['peak_mib'] / n:>11.1f}  {r['success']}",
                    flush=True,
                )


if __name__ == "__main__":
    main()
