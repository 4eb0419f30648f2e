"""The velocity step of ArduCopter's own controllers on the identified model, against the
emulator's controllers on the same model, with the same setpoint (issue 18; docs/results.md).

    ARDUPILOT_SITL=/path/to/arducopter python bench/sitl_step_response.py --out docs/results/sitl_step.png

ArduCopter SITL flies with ``vehicles --backend ardupilot-json`` as its physics: armed in GUIDED,
up to 10 m, then 2 m/s north for 10 s (velocity setpoints, tests/sitl.py ``fly_guided``). The same
firmware then flies the same on its own built-in multicopter physics (``--model quad``), for
reference. The emulator (``vehicles.dynamics.model.Multirotor``: the identified plant under the MRFT-tuned
loops) hovers at 10 m and gets the same 2 m/s north reference. Prints the rise time (10-90 %),
the overshoot and the settling time (2 %) of each, and draws north speed against time from the
step.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from contracts.geo import Home  # noqa: E402
from harness.run.firmware import free_instances  # noqa: E402
from tests.sitl import arducopter, fly_guided, json_physics  # noqa: E402
from vehicles.dynamics.model import Multirotor  # noqa: E402

STEP_MPS, STEP_S = 2.0, 10.0


def firmware_step(model: str, workdir: Path) -> tuple[np.ndarray, np.ndarray]:
    """(t from the step, north speed) of ArduCopter on ``model``: ``json`` (the identified model) or ``quad``."""
    instance = free_instances(1)[0]
    if model == "json":
        with (
            json_physics(instance),
            arducopter(instance, Home(), workdir / "sitl", model="JSON:127.0.0.1") as url,
        ):
            flight = fly_guided(url, north_mps=STEP_MPS, north_s=STEP_S)
    else:
        with arducopter(instance, Home(), workdir / "sitl", model="quad") as url:
            flight = fly_guided(url, north_mps=STEP_MPS, north_s=STEP_S)
    samples = np.array(flight.samples)
    start, end = flight.phases["north"], flight.phases["land"]
    keep = (samples[:, 0] >= start) & (samples[:, 0] <= end)
    return samples[keep, 0] - start, samples[keep, 4]


def emulator_step() -> tuple[np.ndarray, np.ndarray]:
    """(t, north speed) of the emulator's loops on the identified model, from a 10 m hover."""
    model = Multirotor()
    model.reset(position_ned=np.array([[[0.0, 0.0, -10.0]]]), airborne=True)
    t, v = [0.0], [0.0]
    reference = np.array([[[STEP_MPS, 0.0, 0.0]]])
    for k in range(int(STEP_S / model.params.dt)):
        model.step(reference)
        t.append((k + 1) * model.params.dt)
        v.append(float(model.velocity_ned[0, 0, 0]))
    return np.array(t), np.array(v)


def _first(t: np.ndarray, reached: np.ndarray) -> float:
    """The first time at which ``reached`` holds; NaN when it never does."""
    return float(t[np.argmax(reached)]) if reached.any() else float("nan")


def figures(t: np.ndarray, v: np.ndarray) -> dict[str, float]:
    """Rise time 10-90 %, overshoot and 2 % settling time of a step to STEP_MPS (NaN for what a
    step that falls short never reaches)."""
    rise = _first(t, v >= 0.9 * STEP_MPS) - _first(t, v >= 0.1 * STEP_MPS)
    outside = np.nonzero(np.abs(v - STEP_MPS) > 0.02 * STEP_MPS)[0]
    settle = t[outside[-1] + 1] if len(outside) and outside[-1] + 1 < len(t) else float("nan")
    return {"rise_s": float(rise), "overshoot_pct": float(100 * (v.max() / STEP_MPS - 1)), "settling_s": float(settle)}


Curves = dict[str, tuple[np.ndarray, np.ndarray]]


def report(curves: Curves, title: str, out: Path, series: Path | None = None) -> None:
    """Print each step's figures, write the series (``series``) and draw them (``out``)."""
    for name, (t, v) in curves.items():
        f = figures(t, v)
        rise, over, settle = f["rise_s"], f["overshoot_pct"], f["settling_s"]
        print(f"{name:40s} rise {rise:.2f} s  overshoot {over:5.1f} %  settling {settle:.2f} s")
    if series:
        series.write_text(json.dumps({k: [t.tolist(), v.tolist()] for k, (t, v) in curves.items()}))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    for (name, (t, v)), style in zip(curves.items(), ("-", "--", ":")):
        ax.plot(t, v, style, label=name)
    ax.axhline(STEP_MPS, color="grey", lw=0.8)
    ax.set(xlabel="time from the setpoint, s", ylabel="north speed, m/s", title=title)
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    print(f"-> {out}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("sitl_step.png"))
    parser.add_argument("--json", type=Path, help="also write the series here")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        curves = {
            "ArduCopter on the identified model": firmware_step("json", Path(tmp) / "json"),
            "the emulator on the identified model": emulator_step(),
            "ArduCopter on its built-in quad": firmware_step("quad", Path(tmp) / "quad"),
        }
    report(curves, "2 m/s north from a 10 m hover", args.out, args.json)


if __name__ == "__main__":
    main()
