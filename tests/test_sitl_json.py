"""Real ArduCopter on the identified model (issue 18): SITL's JSON backend with ``vehicles
--backend ardupilot-json`` as its physics. Needs the firmware (``ARDUPILOT_SITL``, tests/sitl.py);
CI has none, and covers the physics' side of the protocol with fabricated frames
(tests/test_ardupilot_json.py) and the harness's plan (tests/test_firmware_plan.py)."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from contracts.geo import Home
from harness.recording.reader import Recording
from harness.run.firmware import free_instances
from tests.sitl import arducopter, binary, fly_guided, json_physics

pytestmark = [pytest.mark.sitl, pytest.mark.slow]
SWARM = Path(__file__).parent / "scenarios" / "sitl_json3.toml"
RATE_HZ = 1200
"""SITL's default frame rate for a copter (SIM_RATE_HZ)."""


def test_arducopter_takes_off_flies_north_and_lands_on_the_identified_model_in_lockstep(tmp_path: Path) -> None:
    instance = free_instances(1)[0]
    with json_physics(instance) as said:
        with arducopter(instance, Home(), tmp_path / "sitl", model="JSON:127.0.0.1") as url:
            flight = fly_guided(url, altitude_m=10.0, north_mps=2.0, north_s=10.0)
    t, north, east, down = (list(c) for c in zip(*[s[:4] for s in flight.samples]))
    at = {k: next(i for i, ti in enumerate(t) if ti >= v) for k, v in flight.phases.items() if v <= t[-1]}
    assert min(down[at["armed"] : at["land"]]) < -9.5  # took off to 10 m
    flown = north[at["land"]] - north[at["north"]]
    assert 14.0 < flown < 22.0 and abs(east[at["land"]] - east[at["north"]]) < 2.0  # 2 m/s for 10 s, with the lag
    # landed: the firmware's own land detector disarmed it in LAND, where it took off from (the
    # estimator's height of the ground drifts by tenths of a metre over a flight, by build and machine)
    assert "disarmed" in flight.phases and flight.disarmed_in == "LAND"
    assert abs(down[-1] - down[at["armed"]]) < 1.0
    frames = int(re.findall(r"frames (\d+)", "\n".join(said))[-1])
    # lockstep: the firmware's clock advanced by exactly the frames the physics answered
    assert abs(frames / RATE_HZ - flight.firmware_s) < 2.0, (frames, flight.firmware_s)


def test_three_arducopter_on_the_identified_model_flown_by_the_bundled_policy_reach_their_targets(
    tmp_path: Path,
) -> None:
    exe, _ = binary()
    out = tmp_path / "sitl_json3.mcap"
    done = subprocess.run(
        [sys.executable, "-m", "harness.cli", "run", str(SWARM), "--out", str(out), "--firmware", str(exe)]
        + ["--summary", str(out.with_suffix(".json"))],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    summary = json.loads(out.with_suffix(".json").read_text())
    assert summary["success"] and summary["collisions"] == 0


def test_the_three_in_lockstep_with_the_runs_clock_reach_their_targets_and_are_recorded(tmp_path: Path) -> None:
    """The same swarm on the harness's clock: each physics holds its firmware at every tick until
    the agent decided on it, so the firmware, the models and the agents all step together. At 55 s
    vehicle 1 drops its payload: its agent's DO_GRIPPER moves ArduCopter's gripper servo, whose
    release its physics sees."""
    exe, _ = binary()
    scenario = tmp_path / "sitl_json3_lockstep.toml"
    drop = '\n[[timeline]]\nat_s = 55.0\naction = "drop_payload"\nvehicles = [1]\n'
    scenario.write_text(SWARM.read_text().replace('clock = "realtime"', 'clock = "lockstep"') + drop)
    out = tmp_path / "lockstep.mcap"
    done = subprocess.run(
        [sys.executable, "-m", "harness.cli", "run", str(scenario), "--out", str(out), "--firmware", str(exe)]
        + ["--summary", str(out.with_suffix(".json")), "--quiet"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    summary = json.loads(out.with_suffix(".json").read_text())
    assert summary["success"] and summary["collisions"] == 0 and summary["clock"] == "lockstep"
    with Recording(out) as rec:
        topics = set(rec.topics)
        carried = [(m.log_time_ns, m.json()["payload_kg"]) for m in rec.messages(["swarm/sitl_json3/vehicle/1/truth"])]
    streams = ("truth", "physics", "mavlink/in", "mavlink/out")  # the raw link: its agent's tap
    assert {f"swarm/sitl_json3/vehicle/{i}/{s}" for i in range(3) for s in streams} <= topics
    before = [kg for t, kg in carried if t < 55e9]
    after = [kg for t, kg in carried if t >= 56e9]
    assert set(before) == {0.2} and set(after) == {0.0}
