"""The agents against real firmware: ArduCopter SITL, built from ArduPilot's public source
outside this project, named by ``ARDUPILOT_SITL`` (tests/sitl.py). CI has no firmware: there the
same paths are flown against the emulator (tests/test_external_link.py, tests/test_field.py).

What real ArduCopter does that the companion survives here: it refuses to arm for tens of
seconds after boot (gyros, "Need Position Estimate"), its boot resets the GUIDED mode set before
it was ready, it streams no LOCAL_POSITION_NED until asked, and it disarms an armed vehicle that
does not take off within DISARM_DELAY."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from agents.companion.autopilot_link import Phase
from agents.scenario import load_scenario
from contracts.geo import Home
from tests.sitl import arducopter
from tests.test_external_link import Pilot
from vehicles.autopilot.personas import Mode

pytestmark = [pytest.mark.sitl, pytest.mark.slow]
MIXED = Path(__file__).parent / "scenarios" / "sitl_mixed4.toml"


def test_an_agent_flies_arducopter_to_its_target_then_lands_it(tmp_path: Path) -> None:
    with arducopter(0, Home(), tmp_path / "sitl0") as url:
        pilot = Pilot(url)
        try:
            companion = pilot.agent.companion
            pilot.until(pilot.at_target, "at the target", timeout_s=180.0)
            assert companion.persona is not None and companion.persona.name == "ardupilot"
            pilot.agent.end()
            pilot.until(lambda: companion.phase is Phase.ENDED, "ended", timeout_s=10.0)
            pilot.until(lambda: companion.state.mode is Mode.LAND, "landing", timeout_s=5.0)
            said = [e["detail"].get("text", "") for e in pilot.agent.take_events() if e["kind"] == "autopilot"]
            assert any("Position Estimate" in s or "Arm" in s for s in said), said  # its refusals, recorded
        finally:
            pilot.close()


def test_a_mixed_swarm_of_arducopter_and_emulated_vehicles_reaches_its_targets(tmp_path: Path) -> None:
    """docs/results.md: 2 ArduCopter SITL + 2 emulated vehicles, the bundled policy, one recording."""
    scenario = load_scenario(MIXED)
    homes = [Home(*scenario.environment.origin.to_global(*v.start, 0.0)) for v in scenario.vehicles[:2]]
    out = tmp_path / "sitl_mixed4.mcap"
    with arducopter(0, homes[0], tmp_path / "sitl0"), arducopter(1, homes[1], tmp_path / "sitl1"):
        result = subprocess.run(
            [sys.executable, "-m", "harness.cli", "run", str(MIXED), "--out", str(out)]
            + ["--summary", str(out.with_suffix(".json"))],
            capture_output=True,
            text=True,
            timeout=400,
        )
    assert result.returncode == 0, result.stderr[-3000:]
    summary = json.loads(out.with_suffix(".json").read_text())
    print(json.dumps(summary, indent=1))
    assert summary["success"] and summary["collisions"] == 0, summary
