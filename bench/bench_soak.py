"""Soak: a 50-vehicle lockstep swarm for a long simulated time, twice.

It runs the bundled ``swarm_50`` for ``--duration`` simulated seconds (600 by default), one
process per vehicle and per agent. A run ends when the swarm arrives (after about 100 s), so the
soak's scenario is ``swarm_50`` with a timeline that sends the swarm back to its start grid and out
again at every arrival (``new_target`` on arrival), more legs than the duration holds.

It prints, each ``--every`` wall seconds, the resident memory of the run's processes (the
harness and its descendants, summed by kind), then the messages the recorder lost
(its sequence-number count: 0 expected) and the real-time factor. It runs the same again and
diffs the two recordings (equal expected). The baseline is the memory sample after the first
with every process up: the last one's ratio to it says whether memory stays flat.

    python bench/bench_soak.py [--duration 600] [--every 60] [--group 1] [--vehicles 50]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path

from bench_run import large_scenario

from agents.scenario.validation import load_scenario
from harness.recording.diff import DEFAULT_IGNORE, EXACT, diff
from harness.recording.reader import Recording
from harness.scenarios.bundled import bundled


def _children(pid: int) -> list[int]:
    """Every descendant of ``pid`` (from /proc)."""
    parents: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            parents.setdefault(int(fields[1]), []).append(int(stat.parent.name))
        except (OSError, IndexError, ValueError):
            continue
    out, todo = [], [pid]
    while todo:
        for child in parents.get(todo.pop(), []):
            out.append(child)
            todo.append(child)
    return out


def _rss_mib(pid: int) -> float:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


def soak_scenario(duration: float, out: Path, vehicles: int = 50) -> Path:
    """``swarm_50`` (or ``bench_run.py``'s larger grids for 100 or 200 ``vehicles``) flying between
    its two grids until ``duration``: a ``new_target`` at every arrival (a leg of 120 m takes
    35-40 s; more legs than the duration holds)."""
    if vehicles == 50:
        source, scenario = (files("harness.scenarios") / "swarm_50.toml").read_text(), bundled("swarm_50")
    else:
        path = Path(large_scenario(vehicles, out.parent)[0])
        source, scenario = path.read_text(), load_scenario(path)
    grids = [[list(v.start) for v in scenario.vehicles], [list(v.target) for v in scenario.vehicles]]
    text = source.replace("duration_s = 120.0", f"duration_s = {duration:.1f}")
    for leg in range(int(duration // 20) + 1):
        text += f'\n[[timeline]]\non = "arrival"\naction = "new_target"\ntargets = {json.dumps(grids[leg % 2])}\n'
    out.write_text(text)
    return out


@dataclass(frozen=True)
class Sample:
    """The run's resident memory at one moment, MiB."""

    wall_s: float
    processes: int
    by_kind: dict[str, float]

    @property
    def total(self) -> float:
        return sum(self.by_kind.values())

    def line(self) -> str:
        kinds = ", ".join(f"{k} {v:.0f}" for k, v in sorted(self.by_kind.items()))
        return f"  {self.wall_s:7.0f} s wall, {self.processes} processes: {self.total:8.0f} MiB ({kinds})"


def _kind(pid: int) -> str:
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return "gone"
    head = b" ".join(argv[:3])
    for marker, kind in ((b"-m agents", "agents"), (b"-m vehicles", "vehicles"), (b"recorder", "recorder")):
        if marker in head:
            return kind
    return "harness"


def _sample(root: int, t0: float) -> Sample:
    by_kind: dict[str, float] = {}
    pids = [root, *_children(root)]
    for pid in pids:
        kind = _kind(pid)
        by_kind[kind] = by_kind.get(kind, 0.0) + _rss_mib(pid)
    by_kind.pop("gone", None)
    return Sample(time.monotonic() - t0, len(pids), by_kind)


def soak(scenario: Path, out: Path, duration: float, every: float, group: str) -> tuple[dict, list[Sample]]:
    """One run; its summary and the memory samples."""
    cmd = [sys.executable, "-m", "harness.cli", "run", str(scenario), "--duration", str(duration)]
    cmd += ["--group", group]
    cmd += ["--out", str(out), "--summary", str(out.with_suffix(".json")), "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    samples: list[Sample] = []
    t0 = time.monotonic()
    try:
        while proc.poll() is None:
            time.sleep(min(every, 5.0))
            if not samples or time.monotonic() - t0 - samples[-1].wall_s >= every:
                samples.append(_sample(proc.pid, t0))
                print(samples[-1].line(), flush=True)
        _, err = proc.communicate()
    finally:
        proc.kill()
    if proc.returncode != 0:
        raise SystemExit(f"{scenario.stem} failed:\n{err[-2000:]}")
    return json.loads(out.with_suffix(".json").read_text()), samples


def growth(samples: list[Sample]) -> str:
    """The last sample with every process of the run up against the baseline: the one after the
    first such (before it, memory grows because processes start and load their compiled code)."""
    up = max(s.processes for s in samples)
    first = next(k for k, s in enumerate(samples) if s.processes == up)
    base = samples[min(first + 1, len(samples) - 1)]
    last = [s for s in samples if s.processes == up][-1]  # not one taken as the run stopped
    kinds = ", ".join(f"{k} {last.by_kind.get(k, 0.0) - v:+.0f}" for k, v in sorted(base.by_kind.items()))
    return (
        f"memory {base.total:.0f} MiB at {base.wall_s:.0f} s ({up} processes) -> {last.total:.0f} MiB at "
        f"{last.wall_s:.0f} s: x{last.total / base.total:.4f} ({kinds})"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=600.0, help="simulated seconds")
    parser.add_argument("--every", type=float, default=60.0, help="wall seconds between memory samples")
    parser.add_argument("--group", default="1", help="vehicles (and agents) per process, or auto")
    parser.add_argument("--vehicles", type=int, default=50, help="50 (swarm_50), 100 or 200 (bench_run's grids)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        outs = [Path(tmp) / "a.mcap", Path(tmp) / "b.mcap"]
        scenario = soak_scenario(args.duration, Path(tmp) / f"swarm_{args.vehicles}_soak.toml", args.vehicles)
        for out in outs:
            print(f"swarm_{args.vehicles}, {args.duration:g} s simulated, group {args.group}:", flush=True)
            summary, samples = soak(scenario, out, args.duration, args.every, args.group)
            with Recording(out) as rec:
                lost = rec.metadata()["recorder"]["lost"]
            print(
                f"  ended by {summary['end']} at {summary['simulated_s']:.0f} s simulated, "
                f"real-time factor {summary['real_time_factor']:.2f}x, lost {lost} messages",
                flush=True,
            )
            print(f"  {growth(samples)}", flush=True)
        result = diff(outs[0], outs[1], EXACT, DEFAULT_IGNORE)
        print("the two recordings:", "EQUAL" if result.equal else result.report())


if __name__ == "__main__":
    main()
