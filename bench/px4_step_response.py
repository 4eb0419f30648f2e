"""The velocity step of PX4's own controllers on the identified model, against PX4 on its SIH quad
and against the emulator's PX4 persona, each flown over MAVLink the same way (issue 30;
docs/results.md).

    PX4_SITL=/path/to/build/px4_sitl_default python bench/px4_step_response.py --out docs/results/px4_step.png

Each vehicle is flown by ``tests.px4.fly_offboard``: OFFBOARD, armed, up to 10 m on a position
setpoint, then 2 m/s north for 10 s on velocity setpoints, LAND. PX4 flies the identified model
through ``vehicles --backend px4-hil`` (its simulator interface, at real time), and its own SIH
quadrotor; the emulator is ``python -m vehicles`` with the PX4 persona (the identified plant under
the MRFT-tuned loops). Prints the rise time (10-90 %), the overshoot and the settling time (2 %) of
each, and draws north speed against time from the step.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.sitl_step_response import STEP_MPS, STEP_S, report  # noqa: E402
from contracts.geo import Home  # noqa: E402
from harness.run.ports import free_udp_port  # noqa: E402
from harness.run.supervise import stop_process  # noqa: E402
from tests.px4 import fly_offboard, px4  # noqa: E402
from tests.sitl import GuidedFlight  # noqa: E402


def step_of(flight: GuidedFlight) -> tuple[np.ndarray, np.ndarray]:
    """(t from the step, north speed) of a flight, from its step to its landing."""
    samples = np.array(flight.samples)
    start, end = flight.phases["north"], flight.phases["land"]
    keep = (samples[:, 0] >= start) & (samples[:, 0] <= end)
    return samples[keep, 0] - start, samples[keep, 4]


def px4_step(physics: str, workdir: Path) -> tuple[np.ndarray, np.ndarray]:
    with px4(Home(), workdir, physics=physics, options=("--seed=1",)) as fw:
        return step_of(fly_offboard(fw.url.url, north_mps=STEP_MPS, north_s=STEP_S))


def persona_step() -> tuple[np.ndarray, np.ndarray]:
    port = free_udp_port()
    argv = [sys.executable, "-m", "vehicles", "--persona", "px4", "--bind", f"127.0.0.1:{free_udp_port()}"]
    vehicle = subprocess.Popen(
        [*argv, "--target", f"127.0.0.1:{port}"], stderr=subprocess.DEVNULL, start_new_session=True
    )
    try:
        return step_of(fly_offboard(f"udpin://127.0.0.1:{port}", north_mps=STEP_MPS, north_s=STEP_S))
    finally:
        stop_process(vehicle)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("px4_step.png"))
    parser.add_argument("--json", type=Path, help="also write the series here")
    args = parser.parse_args()
    flights = {
        "PX4 on the identified model (px4-hil)": lambda tmp: px4_step("model", tmp / "model"),
        "the emulator's PX4 persona": lambda tmp: persona_step(),
        "PX4 on its SIH quad": lambda tmp: px4_step("sih", tmp / "sih"),
    }
    curves = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, fly in flights.items():
            print(f"flying {name} ...", flush=True)
            curves[name] = fly(Path(tmp))
    report(curves, "PX4: 2 m/s north from a 10 m hover", args.out, args.json)


if __name__ == "__main__":
    main()
