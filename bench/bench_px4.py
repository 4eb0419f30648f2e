"""PX4 SITL on the identified model in lockstep, against PX4 on its own SIH, side by side.

    PX4_SITL=/path/to/build/px4_sitl_default python bench/bench_px4.py [--seconds 30] [--instances 1,3]

For each count of instances: that many PX4 SITL each on its own ``vehicles --backend px4-hil
--free-run`` physics (the simulator steps as soon as PX4 has answered its last step: lockstep, as
fast as the machine allows), then that many on SIH (PX4's own physics, paced on the wall clock).
Each PX4 sits on the ground, armed by nobody, for ``--seconds`` of wall clock once it is up. The
figure is each firmware's own simulated time per wall second (the real-time factor, from
ATTITUDE's ``time_boot_ms`` on its offboard link), and the ratio of the model's to SIH's in the
same run: SIH is the baseline that runs at 1 by design.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from contextlib import ExitStack
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pymavlink import mavutil  # noqa: E402

from contracts.geo import Home  # noqa: E402
from harness.run import px4_sitl  # noqa: E402
from tests.px4 import px4  # noqa: E402


def firmware_seconds(links: list, until: float) -> list[float]:
    """Each link's last ATTITUDE ``time_boot_ms`` (s) read until the wall clock's ``until``."""
    last = [0.0] * len(links)
    while time.monotonic() < until:
        for i, link in enumerate(links):
            while (msg := link.recv_match(type="ATTITUDE", blocking=False)) is not None:
                last[i] = msg.time_boot_ms / 1000.0
        time.sleep(0.01)
    return last


def real_time_factor(physics: str, count: int, seconds: float, workdir: Path) -> list[float]:
    """Simulated s per wall s of ``count`` PX4 side by side on ``physics`` (``model`` or ``sih``)."""
    with ExitStack() as stack:
        instances = px4_sitl.free_instances(count)
        fws = [
            stack.enter_context(px4(Home(), workdir / f"{physics}{i}", i, physics, ("--free-run", "--quiet-sensors")))
            for i in instances
        ]
        links = [mavutil.mavlink_connection(fw.url.url.replace("udpin://", "udpin:")) for fw in fws]
        for link in links:
            link.wait_heartbeat(timeout=30)
        start = firmware_seconds(links, time.monotonic() + 1.0)
        wall0 = time.monotonic()
        end = firmware_seconds(links, wall0 + seconds)
        wall = time.monotonic() - wall0
        for link in links:
            link.close()
    return [(e - s) / wall for s, e in zip(start, end)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--instances", default="1,3")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        for count in (int(n) for n in args.instances.split(",")):
            model = real_time_factor("model", count, args.seconds, Path(tmp))
            sih = real_time_factor("sih", count, args.seconds, Path(tmp))
            mean_model, mean_sih = sum(model) / count, sum(sih) / count
            print(
                f"{count} PX4: on the model (px4-hil, lockstep) {mean_model:5.2f}x real time "
                f"[{', '.join(f'{r:.2f}' for r in model)}]  on SIH {mean_sih:4.2f}x  "
                f"ratio {mean_model / mean_sih:4.2f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
