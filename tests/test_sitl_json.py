"""Real ArduCopter on the identified model (issue 18): SITL's JSON backend with ``vehicles
--backend ardupilot-json`` as its physics. Needs the firmware (``ARDUPILOT_SITL``, tests/sitl.py);
CI has none, and covers the physics' side of the protocol with fabricated frames
(tests/test_ardupilot_json.py) and the harness's plan (tests/test_firmware_plan.py)."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink

from contracts.geo import Home
from harness.recording.reader import Recording, recorded_run
from harness.run.firmware import FirmwareBinaries, free_instances
from harness.run.rerun import rerun_into
from tests.sitl import arducopter, binary, fly_guided, json_physics

pytestmark = [pytest.mark.sitl, pytest.mark.slow]
SWARM = Path(__file__).parent / "scenarios" / "sitl_json3.toml"
GOLDEN = Path(__file__).resolve().parent.parent / "recordings" / "firmware" / "sitl_json3_lockstep.toml"
"""The golden recording with firmware (its scenario, ``.mcap`` beside it): ``lockstep_scenario()``."""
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


@pytest.fixture(scope="module")
def lockstep_recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The same swarm on the harness's clock, recorded once for the tests below: each physics holds
    its firmware at every tick until the agent decided on it, so the firmware, the models and the
    agents all step together. At 55 s vehicle 1 drops its payload."""
    exe, _ = binary()
    tmp = tmp_path_factory.mktemp("lockstep")
    scenario = tmp / "sitl_json3_lockstep.toml"
    scenario.write_text(lockstep_scenario())
    out = tmp / "lockstep.mcap"
    done = subprocess.run(
        [sys.executable, "-m", "harness.cli", "run", str(scenario), "--out", str(out), "--firmware", str(exe)]
        + ["--summary", str(out.with_suffix(".json")), "--quiet"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return out


def lockstep_scenario() -> str:
    """``sitl_json3`` on the run's clock, with a payload drop at 55 s (recordings/firmware has it too)."""
    drop = '\n[[timeline]]\nat_s = 55.0\naction = "drop_payload"\nvehicles = [1]\n'
    return SWARM.read_text().replace('clock = "realtime"', 'clock = "lockstep"') + drop


def test_the_three_in_lockstep_with_the_runs_clock_reach_their_targets_and_are_recorded(
    lockstep_recording: Path,
) -> None:
    """Vehicle 1's agent's DO_GRIPPER moves ArduCopter's gripper servo, whose release its physics sees."""
    out = lockstep_recording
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


def test_a_lockstep_run_with_three_arducopter_reruns_bit_for_bit(lockstep_recording: Path, tmp_path: Path) -> None:
    """``swarm rerun`` of the recording flies the three firmware again and finds every message the
    same, exactly: the firmware's MAVLink both ways, the physics, the truths, the agents' states
    (docs/architecture.md, "Firmware in lockstep, bit for bit")."""
    exe, _ = binary()
    done = subprocess.run(
        [sys.executable, "-m", "harness.cli", "rerun", str(lockstep_recording), "--firmware", str(exe)]
        + ["--out", str(tmp_path / "again.mcap")],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0 and "EQUAL" in done.stdout, done.stdout[-3000:] + done.stderr[-2000:]


def firmware_banner(path: Path) -> str:
    """The build the firmware of a recording was: what it said first on its link (``Init ArduCopter
    V4.7.0-dev (6a8c9b91)``) and how many parameters it has. Two builds of one commit differ where
    a submodule does (a substitute lwip brings 5 more parameters), and then so do their bits."""
    with Recording(path) as rec:
        name = next(t for t in rec.topics if t.endswith("vehicle/0/mavlink/out"))
        datagrams = [bytes(m.data) for m in rec.messages([name])]
    first = datagrams[0]
    banner = first.split(b"\n\n")[1].decode(errors="replace") if b"\n\n" in first else "?"
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    for datagram in datagrams[1:]:
        for frame in parser.parse_buffer(datagram) or []:
            if frame.get_type() == "PARAM_VALUE":
                return f"{banner}, {frame.param_count} parameters"
    return f"{banner}, no parameters seen"


def test_the_golden_recording_with_arducopter_reruns_bit_for_bit(update_refs: bool, tmp_path: Path) -> None:
    """recordings/firmware/sitl_json3_lockstep: three ArduCopter in lockstep, re-run from the file
    and exactly the same. The firmware's bits are its build's (the same source and compiler), so a
    firmware other than the one it was recorded with is skipped, naming both."""
    exe, _ = binary()
    golden = GOLDEN.with_suffix(".mcap")
    if update_refs:
        done = subprocess.run(
            [sys.executable, "-m", "harness.cli", "run", str(GOLDEN), "--out", str(tmp_path / "new.mcap")]
            + ["--firmware", str(exe), "--quiet"],
            capture_output=True,
            text=True,
            timeout=600,
        )
        assert done.returncode == 0, done.stderr[-3000:]
        shutil.copyfile(tmp_path / "new.mcap", golden)
    assert recorded_run(golden).text == GOLDEN.read_text(), "the scenario changed: --update-refs"
    result = rerun_into(recorded_run(golden), golden, tmp_path / "again.mcap", firmware=FirmwareBinaries(exe))
    assert not isinstance(result, int), f"the re-run failed with exit code {result}"
    made_with, now = firmware_banner(golden), firmware_banner(tmp_path / "again.mcap")
    if made_with != now:
        pytest.skip(f"the golden recording was made with {made_with!r}, this firmware is {now!r}")
    assert result.equal, result.report()
