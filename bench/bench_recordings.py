"""Throughput of the recording tools on one recording of a 10-vehicle run.

It records the bundled ``line_10`` scenario for ``--duration`` simulated seconds (``--group 5``)
twice, with two seeds of a windy copy so that the two files differ everywhere, then times:

- ``doctor`` against the mcap library reading every message with its CRC checks on;
- ``diff`` of a file with its own copy (equal bytes) and of the two seeds (every field decoded
  and compared), both against the mcap library reading the two files;
- playback at an unbounded rate to a subscriber of the run's keys, against reading the same
  messages and publishing them in a bare loop on the same session (reading and transport alone);
- process replay of one agent, in ticks per second, against the recorded run's own tick rate.

Each ratio is tool time over baseline time (lower is better; 1.0: as fast as its floor).

    python bench/bench_recordings.py [--duration 20]
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from mcap.reader import make_reader

from contracts import bus
from harness.recording.diff import diff
from harness.recording.inspection import doctor
from harness.recording.playback import PlaybackOptions, Player
from harness.recording.process_replay import replay_agent
from harness.recording.reader import Recording
from harness.run.ports import free_port
from harness.scenarios.bundled import resolve

WIND = """
wind_mps = [2.0, 1.0, 0.0]
gust_std_mps = 0.5
velocity_noise_mps = 0.05
"""


def record(workdir: Path, duration: float, seed: int) -> tuple[Path, float]:
    """A windy line_10 recording; its tick loop's wall time."""
    _, text = resolve("line_10")
    scenario = workdir / "line_10_windy.toml"
    scenario.write_text(text.replace("[environment]", "[environment]" + WIND, 1))
    out = workdir / f"seed{seed}.mcap"
    summary = out.with_suffix(".json")
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "harness.cli",
            "run",
            str(scenario),
            "--duration",
            str(duration),
            "--group",
            "5",
            "--seed",
            str(seed),
            "--out",
            str(out),
            "--summary",
            str(summary),
            "--quiet",
        ],
        capture_output=True,
        text=True,
    )
    if done.returncode != 0:
        raise SystemExit(done.stderr)
    return out, json.loads(summary.read_text())["wall_s"]


REPEATS = 3


def timed(fn, repeats: int = REPEATS) -> float:
    """Best of ``repeats`` wall times of ``fn()``, s."""
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def read_all(*paths: Path, crcs: bool = False) -> None:
    for path in paths:
        with open(path, "rb") as f:
            for _ in make_reader(f, validate_crcs=crcs).iter_messages(log_time_order=False):
                pass


def playback(path: Path) -> tuple[float, float, int]:
    """(player s, bare loop s, messages) over one router session with one subscriber client."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with (
        bus.open_session(endpoint, router=True) as session,
        bus.open_session(endpoint) as client,
        Recording(path) as rec,
    ):
        inbox = bus.PolledInbox(client, "swarm/**", capacity=1 << 20)
        player = Player(rec, session, PlaybackOptions(rate=1e9, wait_for="any", wait_s=10.0))
        received = 0

        def drained(fn):
            def run() -> None:
                nonlocal received
                fn()
                time.sleep(0.2)  # let the subscriber take the rest, outside the timed part's next round
                received = len(inbox.take_all())

            return run

        bare = timed(
            drained(
                lambda: [player.publishers[m.topic].put(m.log_time_ns, m.data) for m in rec.messages(player.topics)]
            )
        )
        played = timed(drained(player.play))
    return played - 0.2, bare - 0.2, received


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--duration", type=float, default=20.0)
    args = p.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-rec-") as tmp:
        workdir = Path(tmp)
        a, run_wall_s = record(workdir, args.duration, 1)
        b, _ = record(workdir, args.duration, 2)
        copy = workdir / "copy.mcap"
        shutil.copyfile(a, copy)
        with Recording(a) as rec:
            count, ticks = rec.message_count, rec.topics[rec.run_prefix() + "/clock"].count
        print(f"recording: {a.stat().st_size / 1e6:.1f} MB, {count} messages, {ticks} ticks, 10 vehicles")

        t_doctor, t_read = timed(lambda: doctor(a)), timed(lambda: read_all(a, crcs=True))
        print(
            f"doctor:            {count / t_doctor:10.0f} msg/s  read with CRCs {count / t_read:10.0f} msg/s  "
            f"ratio {t_doctor / t_read:.2f}"
        )
        t_read2 = timed(lambda: read_all(a, copy))
        t_same = timed(lambda: diff(a, copy))
        print(
            f"diff (equal):      {2 * count / t_same:10.0f} msg/s  read both      {2 * count / t_read2:10.0f} msg/s"
            f"  ratio {t_same / t_read2:.2f}"
        )
        result = None

        def different() -> None:
            nonlocal result
            result = diff(a, b)

        t_diff = timed(different)
        print(
            f"diff (2 seeds):    {2 * count / t_diff:10.0f} msg/s  read both      {2 * count / t_read2:10.0f} msg/s"
            f"  ratio {t_diff / t_read2:.2f}  ({len(result.differences)} differences)"
        )
        played, bare, received = playback(a)
        print(
            f"playback:          {count / played:10.0f} msg/s  read and put   {count / bare:10.0f} msg/s  "
            f"ratio {played / bare:.2f}  ({received} received by the subscriber)"
        )
        t_replay = timed(lambda: replay_agent(a, 3), repeats=1)
        print(
            f"process replay:    {ticks / t_replay:10.0f} ticks/s  the run itself {ticks / run_wall_s:8.0f} ticks/s"
            f"  ratio {t_replay / run_wall_s:.2f}"
        )


if __name__ == "__main__":
    main()
