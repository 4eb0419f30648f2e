"""Soak: a 50-vehicle lockstep swarm for a long simulated time, twice.

It runs the bundled ``swarm_50`` for ``--duration`` simulated seconds (600 by default), one
process per vehicle and per agent. A run ends when the swarm arrives (about 110 s), so the soak's
scenario is ``swarm_50`` with a timeline that sends the swarm back to its start grid and out
again at every arrival (``new_target`` on arrival), more legs than the duration holds.

It prints, each ``--every`` wall seconds, the resident memory of the run's processes (the
harness's children and theirs, summed, and the largest one), then the messages the recorder lost
(its sequence-number count: 0 expected) and the real-time factor. It runs the same again and
diffs the two recordings (equal expected). The baseline is the first memory sample: the last
one's ratio to it says whether memory stays flat.

    python bench/bench_soak.py [--duration 600] [--every 60] [--group 1]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from importlib.resources import files
from pathlib import Path

from harness.bundled import bundled
from harness.diff import DEFAULT_IGNORE, EXACT, diff
from harness.mcap_reader import Recording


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


def soak_scenario(duration: float, out: Path) -> Path:
    """``swarm_50`` flying between its two grids until ``duration``: a ``new_target`` at every
    arrival (one leg is about 110 s; a leg more than the duration holds)."""
    source = files("harness.scenarios") / "swarm_50.toml"
    scenario = bundled("swarm_50")
    grids = [[list(v.start) for v in scenario.vehicles], [list(v.target) for v in scenario.vehicles]]
    text = source.read_text().replace("duration_s = 120.0", f"duration_s = {duration:.1f}")
    for leg in range(int(duration // 60) + 1):
        text += f'\n[[timeline]]\non = "arrival"\naction = "new_target"\ntargets = {json.dumps(grids[leg % 2])}\n'
    out.write_text(text)
    return out


def soak(
    scenario: Path, out: Path, duration: float, every: float, group: int
) -> tuple[dict, list[tuple[float, float, float]]]:
    """One run; its summary and the memory samples (wall s, total MiB, largest MiB)."""
    cmd = [sys.executable, "-m", "harness.cli", "run", str(scenario), "--duration", str(duration)]
    cmd += ["--group", str(group)]
    cmd += ["--out", str(out), "--summary", str(out.with_suffix(".json")), "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    samples, t0 = [], time.monotonic()
    try:
        while proc.poll() is None:
            time.sleep(min(every, 5.0))
            if not samples or time.monotonic() - t0 - samples[-1][0] >= every:
                rss = [_rss_mib(p) for p in [proc.pid, *_children(proc.pid)]]
                samples.append((time.monotonic() - t0, sum(rss), max(rss, default=0.0)))
                wall, total, largest = samples[-1]
                print(f"  {wall:7.0f} s wall: {total:8.0f} MiB in all, largest {largest:5.0f} MiB", flush=True)
        _, err = proc.communicate()
    finally:
        proc.kill()
    if proc.returncode != 0:
        raise SystemExit(f"swarm_50 failed:\n{err[-2000:]}")
    return json.loads(out.with_suffix(".json").read_text()), samples


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=600.0, help="simulated seconds")
    parser.add_argument("--every", type=float, default=60.0, help="wall seconds between memory samples")
    parser.add_argument("--group", type=int, default=1, help="vehicles (and agents) per process")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        outs = [Path(tmp) / "a.mcap", Path(tmp) / "b.mcap"]
        scenario = soak_scenario(args.duration, Path(tmp) / "swarm_50_soak.toml")
        for out in outs:
            print(f"swarm_50, {args.duration:g} s simulated, group {args.group}:", flush=True)
            summary, samples = soak(scenario, out, args.duration, args.every, args.group)
            with Recording(out) as rec:
                lost = rec.metadata()["recorder"]["lost"]
            first, last = samples[0][1], samples[-1][1]
            print(
                f"  ended by {summary['end']} at {summary['simulated_s']:.0f} s simulated, "
                f"real-time factor {summary['real_time_factor']:.2f}x, lost {lost} messages, memory "
                f"{first:.0f} -> {last:.0f} MiB (x{last / first:.3f} of the first sample)",
                flush=True,
            )
        result = diff(outs[0], outs[1], EXACT, DEFAULT_IGNORE)
        print("the two recordings:", "EQUAL" if result.equal else result.report())


if __name__ == "__main__":
    main()
