"""Where a large lockstep run's time goes: CPU per simulated second by process kind, in steady state.

It starts ``swarm run swarm_50`` (``--vehicles`` 100 or 200: ``bench_run.py``'s larger grids),
one process per vehicle and per agent (or ``--group K``, or ``auto``), waits
until the clock has run ``--settle`` simulated seconds (start-up and take-off behind it), then
reads every process's CPU time (``/proc/<pid>/stat``) and the clock twice, ``--window`` wall
seconds apart. It prints, per kind (harness, recorder, agents, vehicles), the CPU seconds spent per
simulated second and its share, and the run's real-time factor over the window. The baseline is
the machine's capacity: the cores times the wall time of the window; the ratio is how much of it
the run uses. A second table splits each kind's CPU between its main threads and its Zenoh
threads, user and system time. With ``--profile`` it also samples ``--profile-processes`` agents
and vehicles, the harness and the recorder with py-spy (``pip install py-spy``; GIL-holding
samples only) and prints each kind's top functions.

    python bench/bench_where.py [--group 1] [--settle 20] [--window 20] [--profile]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections import Counter, defaultdict
from pathlib import Path
from typing import IO

import zenoh
from bench_run import large_scenario

TICKS = os.sysconf("SC_CLK_TCK")


def _processes(root: int) -> dict[int, str]:
    """Every descendant of ``root`` with its kind (from its command line), ``root`` as the harness."""
    parents: dict[int, list[int]] = defaultdict(list)
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            parents[int(stat.read_text().rsplit(")", 1)[1].split()[1])].append(int(stat.parent.name))
        except (OSError, IndexError, ValueError):
            continue
    kinds, todo = {root: "harness"}, [root]
    while todo:
        for child in parents.get(todo.pop(), []):
            try:
                argv = Path(f"/proc/{child}/cmdline").read_bytes().split(b"\0")
            except OSError:
                continue
            module = argv[2].decode() if len(argv) > 2 and argv[1] == b"-m" else "other"
            kinds[child] = {"vehicles": "vehicles", "agents": "agents", "harness.recording.recorder": "recorder"}.get(
                module, "other"
            )
            todo.append(child)
    return kinds


def _cpu_s(pid: int) -> float:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / TICKS
    except (OSError, IndexError, ValueError):
        return 0.0


def _threads(pid: int) -> dict[str, tuple[float, float]]:
    """CPU seconds (user, system) of a process's threads: ``main``, and the others (Zenoh's
    runtime and callback threads, the only other threads these processes have) as ``zenoh``."""
    out = {"main": (0.0, 0.0), "zenoh": (0.0, 0.0)}
    for stat in Path(f"/proc/{pid}/task").glob("*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        name = "main" if stat.parent.name == str(pid) else "zenoh"
        user, system = out[name]
        out[name] = (user + int(fields[11]) / TICKS, system + int(fields[12]) / TICKS)
    return out


def _thread_table(kinds: dict[int, str], before: dict, after: dict, sim_s: float) -> None:
    """Per kind: CPU s per simulated s of the main threads and of the Zenoh threads, user + system."""
    print(f"{'kind':>10} {'thread':>7} {'user':>6} {'system':>6}  (CPU s per simulated s)")
    for kind in ("vehicles", "agents", "harness", "recorder"):
        for thread in ("main", "zenoh"):
            user = system = 0.0
            for pid, k in kinds.items():
                if k == kind and pid in after and pid in before:
                    user += after[pid][thread][0] - before[pid][thread][0]
                    system += after[pid][thread][1] - before[pid][thread][1]
            print(f"{kind:>10} {thread:>7} {user / sim_s:6.3f} {system / sim_s:6.3f}")


class Clock:
    """The run's newest clock tick, heard on its router (found on a child's command line)."""

    def __init__(self, endpoint: str, run: str) -> None:
        conf = zenoh.Config()
        conf.insert_json5("mode", '"client"')
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
        self.session = zenoh.open(conf)
        self.t_ns = 0
        self._sub = self.session.declare_subscriber(f"swarm/{run}/clock", self._take)

    def _take(self, sample: zenoh.Sample) -> None:
        self.t_ns = max(self.t_ns, json.loads(sample.payload.to_bytes())["t_ns"])

    def close(self) -> None:
        self.session.close()


def _endpoint(kinds: dict[int, str]) -> str | None:
    for pid in kinds:
        for arg in Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0") if Path(f"/proc/{pid}").exists() else []:
            if arg.startswith(b"--bus="):
                return arg.removeprefix(b"--bus=").decode()
    return None


def _profile(groups: dict[str, list[int]], seconds: float, tmp: Path) -> dict[str, tuple[int, list[tuple[str, float]]]]:
    """py-spy's top functions (own samples) of each kind's ``pids`` together, all sampled at the
    same time (the run may end soon), as shares of the kind's samples; and its number of samples.
    Each of 50 processes is busy a few percent of the time, so one process sampled alone yields
    too few samples to mean anything."""
    spy = str(Path(sys.executable).with_name("py-spy"))
    outs = {(kind, pid): tmp / f"{kind}.{pid}.txt" for kind, pids in groups.items() for pid in pids}
    procs = [
        subprocess.Popen(
            [spy, "record", "--pid", str(pid), "--duration", str(int(seconds)), "--rate", "200"]
            + ["--format", "raw", "--gil", "--output", str(o)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        for (_, pid), o in outs.items()
    ]
    for p in procs:
        p.wait()
    result = {}
    for kind in groups:
        own: Counter[str] = Counter()
        total = 0
        for (k, _), o in outs.items():
            for line in o.read_text().splitlines() if k == kind and o.exists() else []:
                stack, _, count = line.rpartition(" ")
                total += int(count)
                own[stack.split(";")[-1]] += int(count)
        result[kind] = (total, [(frame, n / total) for frame, n in own.most_common(12)] if total else [])
    return result


def _still_running(proc: subprocess.Popen, log: IO[bytes]) -> None:
    """Stop with the run's last words if it ended before it was measured."""
    if proc.poll() is not None:
        log.seek(0)
        tail = log.read().decode(errors="replace").splitlines()[-20:]
        raise SystemExit(f"the run ended (exit {proc.returncode}) before it was measured:\n" + "\n".join(tail))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--group", default="1", help="vehicles per process, or auto")
    parser.add_argument("--vehicles", type=int, default=50, help="50 (swarm_50), 100 or 200 (bench_run's grids)")
    parser.add_argument("--settle", type=float, default=20.0, help="simulated seconds before measuring")
    parser.add_argument("--window", type=float, default=20.0, help="wall seconds measured")
    parser.add_argument("--profile", action="store_true", help="also sample the processes with py-spy")
    parser.add_argument("--profile-processes", type=int, default=6, help="processes of each kind sampled")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "where.mcap"
        scenario = "swarm_50" if args.vehicles == 50 else large_scenario(args.vehicles, Path(tmp))[0]
        name = Path(scenario).stem
        cmd = [sys.executable, "-m", "harness.cli", "run", scenario, "--group", args.group, "--quiet"]
        log = open(Path(tmp) / "run.log", "w+b")  # noqa: SIM115  # closed with the directory
        proc = subprocess.Popen([*cmd, "--duration", "600", "--out", str(out)], stdout=log, stderr=subprocess.STDOUT)
        try:
            endpoint = None
            while endpoint is None:
                time.sleep(1.0)
                _still_running(proc, log)
                endpoint = _endpoint(_processes(proc.pid))
            clock = Clock(endpoint, name)
            while clock.t_ns < args.settle * 1e9:
                time.sleep(0.5)
                _still_running(proc, log)
            kinds = _processes(proc.pid)
            threads0 = {p: _threads(p) for p in kinds}
            before, t0, w0 = {p: _cpu_s(p) for p in kinds}, clock.t_ns, time.monotonic()
            time.sleep(args.window)
            after, t1, w1 = {p: _cpu_s(p) for p in kinds}, clock.t_ns, time.monotonic()
            threads1 = {p: _threads(p) for p in kinds}
            if proc.poll() is not None or not all(Path(f"/proc/{p}").exists() for p in kinds):
                raise SystemExit(f"the run ended inside the window ({name} arrived): a shorter --settle or --window")
            sim_s, wall_s = (t1 - t0) / 1e9, w1 - w0
            by_kind: Counter[str] = Counter()
            for p, kind in kinds.items():
                by_kind[kind] += after[p] - before[p]
            total = sum(by_kind.values())
            rtf = sim_s / wall_s
            print(f"{name}, group {args.group}: {sim_s:.1f} s simulated in {wall_s:.1f} s wall: {rtf:.2f}x real time")
            print(f"{'kind':>10} {'processes':>9} {'CPU s/sim-s':>11} {'share':>6}")
            for kind, cpu in by_kind.most_common():
                n = sum(1 for k in kinds.values() if k == kind)
                print(f"{kind:>10} {n:>9} {cpu / sim_s:>11.3f} {cpu / total:>6.1%}")
            cores = os.cpu_count() or 1
            capacity = cores * wall_s
            used = f"used {total:.1f} ({total / capacity:.0%})"
            print(f"baseline: {cores} cores x {wall_s:.1f} s = {capacity:.1f} CPU s; {used}")
            _thread_table(kinds, threads0, threads1, sim_s)
            if args.profile:
                groups = {
                    kind: [p for p, k in kinds.items() if k == kind][: args.profile_processes]
                    for kind in ("harness", "recorder", "agents", "vehicles")
                }
                for kind, (samples, top) in _profile(groups, 10, Path(tmp)).items():
                    print(f"{kind} ({len(groups[kind])} processes, {samples} samples), top own frames:")
                    for frame, share in top:
                        print(f"  {share:6.1%}  {frame}")
            clock.close()
        finally:
            proc.terminate()
            try:
                proc.wait(30)
            except subprocess.TimeoutExpired:
                proc.kill()


if __name__ == "__main__":
    main()
