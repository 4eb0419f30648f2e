"""The agents and MAVSDK against real PX4: PX4 SITL v1.16 on its SIH physics, built from PX4's
public source outside this project, named by ``PX4_SITL`` (tests/px4.py). CI has no firmware:
there the PX4 persona of the emulator flies the same paths (tests/test_mavsdk.py,
tests/test_px4_plan.py).

What real PX4 does that the companion survives here: it refuses to arm ("Arming denied: Resolve
system health failures first") until its estimator has settled, some seconds after boot; it
switches to OFFBOARD only once setpoints stream.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from mavsdk import ComponentType, Configuration, Mavsdk

from contracts.geo import Home
from harness.recording.inspection import delivery
from harness.recording.reader import Recording
from harness.run.px4_sitl import Px4Sitl
from tests.px4 import build, px4
from tests.sitl import binary as ardupilot_binary
from tests.test_mavsdk import fly_the_first_flight
from tests.test_run import swarm_run

pytestmark = [pytest.mark.px4, pytest.mark.slow]
MIXED = Path(__file__).parent / "scenarios" / "px4_mixed3.toml"
ON_MODEL = Path(__file__).parent / "scenarios" / "px4_model3.toml"


def test_mavsdk_flies_px4_sitl_as_it_flies_the_px4_persona(tmp_path: Path) -> None:
    """The first flight of tests/test_mavsdk.py, unchanged, against PX4 itself."""
    with px4(Home(), tmp_path / "px4") as fw:
        fly_with_mavsdk(fw)


def fly_with_mavsdk(fw: Px4Sitl) -> None:
    """MAVSDK finds PX4 on its offboard link, with PX4's own system id, and flies the first flight."""
    drone = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        drone.add_any_connection(fw.url.url)
        system = drone.first_autopilot(30.0)
        assert system is not None, "MAVSDK did not discover PX4"
        assert system.get_system_id() == fw.instance + 1
        fly_the_first_flight(system)
    finally:
        drone.destroy()


def test_mavsdk_flies_px4_on_the_identified_model_as_on_sih(tmp_path: Path) -> None:
    """The same first flight, PX4 flying the identified model through its simulator interface
    (``vehicles --backend px4-hil``), paced at real time."""
    with px4(Home(), tmp_path / "px4", physics="model", options=("--seed=3",)) as fw:
        fly_with_mavsdk(fw)
    physics = (tmp_path / "px4_physics.log").read_text()
    assert "refused" not in physics, physics


def test_a_mixed_swarm_of_px4_sitl_and_an_emulated_vehicle_reaches_its_targets(tmp_path: Path) -> None:
    """2 PX4 SITL on SIH, started by the run, and 1 emulated vehicle; the bundled policy; one
    recording with PX4's own MAVLink in it (docs/results.md)."""
    out = tmp_path / "px4_mixed3.mcap"
    result = swarm_run(MIXED, out, "--px4", str(build()), timeout=400)
    assert result.returncode == 0, result.stderr[-3000:]
    summary = json.loads(out.with_suffix(".json").read_text())
    assert summary["success"] and summary["collisions"] == 0, summary
    assert all(v["final_distance_m"] <= 2.0 for v in summary["vehicles"])
    with Recording(out) as rec:
        topics = set(rec.topics)
    links = {f"swarm/px4_mixed3/vehicle/{i}/mavlink/{way}" for i in (0, 1) for way in ("in", "out")}
    assert links <= topics  # PX4's link as its agent heard it, both ways
    logs = out.with_suffix(".logs")
    assert "Ready for takeoff" in (logs / "firmware_0.log").read_text()


@pytest.mark.sitl
def test_px4_arducopter_and_an_emulated_vehicle_fly_one_swarm(tmp_path: Path) -> None:
    """Every kind at once: PX4 SITL on SIH, ArduCopter SITL on the identified model, an emulated
    vehicle; one scenario, one recording, the bundled policy (docs/results.md)."""
    arducopter, _ = ardupilot_binary()
    scenario = Path(__file__).parent / "scenarios" / "firmware_mixed3.toml"
    out = tmp_path / "firmware_mixed3.mcap"
    result = swarm_run(scenario, out, "--px4", str(build()), "--firmware", str(arducopter), timeout=500)
    assert result.returncode == 0, result.stderr[-3000:]
    summary = json.loads(out.with_suffix(".json").read_text())
    assert summary["success"] and summary["collisions"] == 0, summary
    with Recording(out) as rec:
        topics = set(rec.topics)
    raw = {f"swarm/firmware_mixed3/vehicle/{i}/mavlink/{way}" for i in (0, 1, 2) for way in ("in", "out")}
    assert raw | {"swarm/firmware_mixed3/vehicle/1/physics"} <= topics


def test_three_px4_on_the_identified_model_fly_the_swarm_in_lockstep(tmp_path: Path) -> None:
    """Three PX4 SITL, each on its own ``px4-hil`` physics, held at every tick of the run's clock;
    the bundled policy; the physics and PX4's MAVLink in the recording, nothing lost (docs/results.md)."""
    out = tmp_path / "px4_model3.mcap"
    result = swarm_run(ON_MODEL, out, "--px4", str(build()), timeout=400)
    assert result.returncode == 0, result.stderr[-3000:]
    summary = json.loads(out.with_suffix(".json").read_text())
    assert summary["success"] and summary["collisions"] == 0, summary
    assert all(v["final_distance_m"] <= 2.0 for v in summary["vehicles"])
    with Recording(out) as rec:
        topics = set(rec.topics)
        channels = delivery(rec)
    streams = {f"swarm/px4_model3/vehicle/{i}/{s}" for i in range(3) for s in ("physics", "truth", "mavlink/in")}
    assert streams <= topics
    assert all(c.get("lost", 0) == 0 and c.get("sent") is not None for c in channels.values()), channels
    for i in range(3):
        physics = (out.with_suffix(".logs") / f"physics_{i}.log").read_text()
        assert "refused" not in physics and " late " not in physics, physics
