"""Faults in whole lockstep runs: what the harness notices and records, how the survivors fly on,
and that a run with faults is as repeatable as one without (tests/scenarios/faults4.toml).

Run A strikes every fault there is; run B is run A with a vehicle frozen for longer than the
lateness report's interval, and the recorder frozen too. Lockstep hides a freeze, so the two must
not differ but for the freezes' own events.
"""

from __future__ import annotations

import contextlib
import io
import json
import re
from dataclasses import dataclass
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink

from agents.scenario import parse_scenario
from contracts.units import NS
from harness.recording.diff import DEFAULT_IGNORE, diff
from harness.recording.inspection import doctor
from harness.recording.reader import Recording
from harness.run.command import RunOptions, run_scenario

pytestmark = pytest.mark.slow
SCENARIO = Path(__file__).resolve().parent / "scenarios" / "faults4.toml"
FAULTS = """
[[timeline]]
action = "kill"
process = "agent"
vehicles = [0]
at_s = 8.0

[[timeline]]
action = "kill"
process = "vehicle"
vehicles = [1]
at_s = 8.0

[[timeline]]
action = "link"
vehicles = [2]
at_s = 8.0
drop_percent = 30
delay_ms = 300
for_s = 5

[[timeline]]
action = "radio"
vehicles = [3]
at_s = 8.0
drop_percent = 20
delay_ms = 200

[[timeline]]
action = "gps_loss"
vehicles = [0]
at_s = 10.0

[[timeline]]
action = "battery"
vehicles = [3]
at_s = 12.0
level_percent = 10
"""
FREEZE = """
[[timeline]]
action = "freeze"
process = "vehicle"
vehicles = [3]
at_s = 10.0
for_s = 2.5

[[timeline]]
action = "freeze"
process = "recorder"
at_s = 14.0
for_s = 1.5
"""


@dataclass
class Run:
    path: Path
    code: int
    summary: dict
    stderr: str


def _run(tmp: Path, name: str, extra: str) -> Run:
    text = SCENARIO.read_text() + extra
    out = tmp / f"{name}.mcap"
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(err):
        code = run_scenario(parse_scenario(text, str(SCENARIO)), text, out, RunOptions(), tmp / f"{name}.json")
    return Run(out, code, json.loads((tmp / f"{name}.json").read_text()), err.getvalue())


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Run, Run]:
    tmp = tmp_path_factory.mktemp("faults")
    return _run(tmp, "a", FAULTS), _run(tmp, "b", FAULTS + FREEZE)


def _messages(path: Path, suffix: str) -> list[tuple[int, bytes]]:
    with Recording(path) as rec:
        return [(m.log_time_ns, m.data) for m in rec.messages() if m.topic.endswith(suffix)]


def _events(path: Path) -> list[dict]:
    return [json.loads(data) for _, data in _messages(path, "/event")]


def _frames(path: Path, vehicle: int) -> list[tuple[int, mavlink.MAVLink_message]]:
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    return [
        (t, f) for t, data in _messages(path, f"vehicle/{vehicle}/mavlink/out") for f in parser.parse_buffer(data) or []
    ]


def _texts(path: Path, vehicle: int) -> list[tuple[float, str]]:
    return [(t / NS, f.text) for t, f in _frames(path, vehicle) if f.get_type() == "STATUSTEXT"]


def test_the_run_goes_on_and_is_scored_on_what_remains(runs: tuple[Run, Run]) -> None:
    a, _ = runs
    assert a.code == 0, a.stderr
    s = a.summary
    assert s["success"] and s["end"] == "arrived"
    assert s["lost"] == {"agents": [0], "vehicles": [1]}
    assert [f["action"] for f in s["faults"]] == ["kill", "kill", "link", "radio", "gps_loss", "battery"]
    assert {v["id"] for v in s["vehicles"] if v["arrival_s"] is not None} == {2, 3}
    assert "lost: agents [0], vehicles [1]; scored on the 2 of 4 left whole" in a.stderr
    assert doctor(a.path).ok


def test_every_fault_and_the_kills_exits_are_recorded_at_their_tick(runs: tuple[Run, Run]) -> None:
    a, _ = runs
    events = _events(a.path)
    faults = [(e["t_ns"], e["name"]) for e in events if e["kind"] == "fault"]
    assert faults == [
        (8 * NS, "kill"),
        (8 * NS, "kill"),
        (8 * NS, "link"),
        (8 * NS, "radio"),
        (10 * NS, "gps_loss"),
        (12 * NS, "battery"),
    ]
    exits = {e["name"]: (e["t_ns"], e["detail"]["returncode"]) for e in events if e["kind"] == "process_exited"}
    assert exits["agent/0"] == exits["vehicle/1"] == (8 * NS, -9)


def test_neighbours_stop_hearing_a_dead_agent_at_the_tick_it_dies(runs: tuple[Run, Run]) -> None:
    a, _ = runs
    heard_zero = [
        t for t, data in _messages(a.path, "agent/2/tick") if any(n["id"] == 0 for n in json.loads(data)["neighbours"])
    ]
    assert heard_zero and max(heard_zero) < 8 * NS
    assert max(t for t, _ in _messages(a.path, "agent/0/tick")) < 8 * NS  # the dead get no ticks


def test_the_vehicle_of_a_dead_agent_falls_back_and_descends_on_simulated_time(runs: tuple[Run, Run]) -> None:
    a, _ = runs
    texts = _texts(a.path, 0)
    fallback = next(t for t, text in texts if text == "Failsafe: offboard signal lost, position mode")
    assert fallback == pytest.approx(9.0, abs=0.15)  # COM_OF_LOSS_T after the last setpoint
    # POSCTL without a pilot is PX4's emergency descent, which needs no position: the GPS loss at
    # 10 s adds nothing to it
    assert not [text for _, text in texts if text.startswith("Failsafe: no position estimate")]
    truths = [json.loads(d) for _, d in _messages(a.path, "vehicle/0/truth")]
    assert truths[-1]["on_ground"] and not truths[80]["on_ground"]


def test_the_agent_of_a_dead_vehicle_loses_its_link_and_the_vehicle_is_gone(runs: tuple[Run, Run]) -> None:
    a, _ = runs
    lost = [e for e in _events(a.path) if e["kind"] == "phase" and e["name"] == "lost"]
    assert [(e["detail"]["agent"], e["t_ns"]) for e in lost] == [(1, pytest.approx(11.1 * NS, abs=0.15 * NS))]
    assert max(t for t, _ in _messages(a.path, "vehicle/1/truth")) == 8 * NS


def test_a_degraded_link_loses_a_share_of_the_frames(runs: tuple[Run, Run]) -> None:
    a, _ = runs
    window = (8 * NS, 13 * NS)

    def count(vehicle: int) -> int:
        return sum(window[0] <= t < window[1] for t, _ in _frames(a.path, vehicle))

    assert 0.55 < count(2) / count(3) < 0.85  # 30 % dropped (vehicle 3: the same telemetry, whole)


def test_a_degraded_radio_delays_what_its_agent_hears(runs: tuple[Run, Run]) -> None:
    a, _ = runs
    ages = [(t, t - n["t_ns"]) for t, data in _messages(a.path, "agent/3/tick") for n in json.loads(data)["neighbours"]]
    assert all(age == NS // 10 for t, age in ages if t < 8 * NS)
    later = [age for t, age in ages if t >= 9 * NS]
    assert later and all(age >= 3 * NS // 10 for age in later)


def test_a_battery_fault_sets_the_level(runs: tuple[Run, Run]) -> None:
    a, _ = runs
    levels = [(t, f.battery_remaining) for t, f in _frames(a.path, 3) if f.get_type() == "SYS_STATUS"]
    assert all(level > 50 for t, level in levels if t < 12 * NS)
    assert all(level <= 10 for t, level in levels if t > 12 * NS)


def test_a_frozen_vehicle_is_reported_late_and_the_lockstep_run_does_not_change(runs: tuple[Run, Run]) -> None:
    a, b = runs
    assert b.code == 0, b.stderr
    # The freeze lands as tick 10.0 begins; vehicle 3 may have stepped to 10.0 and sent its
    # agent that tick's telemetry just before (it does so once its agent's datagram of 9.9 is
    # in, a race with the harness that lockstep hides): then agent 3's state of 10.0 is in.
    late = r"waiting: tick at t=10\.[01] s: no state from agents \[3?\], no truth from vehicles \[3\] for 2\.\d s"
    assert re.search(late, b.stderr)
    assert "(vehicle/3 frozen by the timeline)" in b.stderr
    result = diff(
        a.path,
        b.path,
        ignore=(*DEFAULT_IGNORE, "event", "metadata/recorder", "attachment/scenario.toml", "metadata/summary:faults*"),
    )
    assert result.equal, result.report()
    faults = [(e["name"], e["detail"].get("process")) for e in _events(b.path) if e["kind"] == "fault"]
    assert ("freeze", "vehicle") in faults and ("freeze", "recorder") in faults


# ----------------------------------------------------------------------------- the wall clock
def test_on_the_wall_clock_an_agents_radio_fault_delays_what_it_sends_and_hears(tmp_path: Path) -> None:
    """The agents hear each other directly on the wall clock; the faulty agent's process plays
    its radio fault: its states reach its neighbour half a second late (the run still flies)."""
    scenario = Path(__file__).resolve().parent / "scenarios" / "realtime2.toml"
    text = scenario.read_text() + '\n[[timeline]]\naction = "radio"\nvehicles = [0]\nat_s = 0.1\ndelay_ms = 500\n'
    out = tmp_path / "radio.mcap"
    with contextlib.redirect_stdout(io.StringIO()):
        code = run_scenario(parse_scenario(text, str(scenario)), text, out, RunOptions(quiet=True))
    assert code == 0
    states = [json.loads(d) for _, d in _messages(out, "agent/1/state")]
    ages = [s["t_ns"] - t for s in states for i, t in s.get("heard", []) if i == 0]
    assert ages and min(ages) >= 500_000_000, ages[:5]
