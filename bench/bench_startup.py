"""What a vehicle or an agent process costs before its first tick: CPU seconds from its start to
the run's first tick (by then every process has declared itself ready), per process kind.

It runs ``swarm run`` of the bundled ``training`` scenario (3 vehicles, a process each), hears
the run's clock on its router, and at the first tick reads every vehicle and agent process's
CPU time (``/proc/<pid>/schedstat``: run time in nanoseconds). The baselines, measured in the same
run: the CPU of a bare interpreter (``python -c pass``), of ``import numpy`` and of ``import
numba``, each the median of ``--repeats`` processes.

    python bench/bench_startup.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench_where import Clock, _endpoint, _processes


def run_ns(pid: int) -> int:
    """CPU time a process has run so far (its main thread and every other), ns."""
    total = 0
    for stat in Path(f"/proc/{pid}/task").glob("*/schedstat"):
        try:
            total += int(stat.read_text().split()[0])
        except (OSError, IndexError, ValueError):
            continue
    return total


def child_cpu_s(code: str) -> float:
    """CPU seconds (user + system) of ``python -c code``."""
    before = _children_cpu()
    subprocess.run([sys.executable, "-c", code], check=True)
    return _children_cpu() - before


def _children_cpu() -> float:
    import resource

    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def at_first_tick(workdir: Path) -> dict[str, list[float]]:
    """CPU seconds of every vehicle and agent process of ``training`` at its first tick, by kind."""
    out = workdir / "startup.mcap"
    cmd = [sys.executable, "-m", "harness.cli", "run", "training", "--group", "1", "--quiet"]
    proc = subprocess.Popen([*cmd, "--duration", "5", "--out", str(out)], stdout=subprocess.DEVNULL)
    try:
        endpoint = None
        while endpoint is None:
            time.sleep(0.05)
            if proc.poll() is not None:
                raise SystemExit("the run ended before its clock was heard")
            endpoint = _endpoint(_processes(proc.pid))
        clock = Clock(endpoint, "training")
        while clock.t_ns == 0 and proc.poll() is None:
            time.sleep(0.005)
        kinds = _processes(proc.pid)
        cpu = {p: run_ns(p) / 1e9 for p, k in kinds.items() if k in ("vehicles", "agents")}
        clock.close()
    finally:
        proc.wait(60)
    by_kind: dict[str, list[float]] = {}
    for pid, seconds in cpu.items():
        by_kind.setdefault(kinds[pid], []).append(seconds)
    return by_kind


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    codes = {"python -c pass": "pass", "import numpy": "import numpy", "import numba": "import numba"}
    baselines = {name: statistics.median(child_cpu_s(c) for _ in range(args.repeats)) for name, c in codes.items()}
    with tempfile.TemporaryDirectory() as tmp:
        runs = [at_first_tick(Path(tmp)) for _ in range(args.repeats)]
    print(f"{'what':>24} {'CPU s':>7} {'ratio to python -c pass':>24}")
    bare = baselines["python -c pass"]
    for name, seconds in baselines.items():
        print(f"{name:>24} {seconds:7.3f} {seconds / bare:24.1f}")
    for kind in ("vehicles", "agents"):
        values = [s for run in runs for s in run.get(kind, [])]
        median = statistics.median(values)
        print(f"{kind + ' process, ready':>24} {median:7.3f} {median / bare:24.1f}   ({len(values)} processes)")


if __name__ == "__main__":
    main()
