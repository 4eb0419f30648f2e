"""``swarm run`` end to end through real processes: vehicles, agents, recorder, harness."""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader
from pymavlink.dialects.v20 import common as mavlink

from contracts import __version__
from harness.recording.run_facts import RunFacts
from harness.run.launch import member_names
from harness.run.supervise import stop_process

SCENARIOS = Path(__file__).parent / "scenarios"
QUICK = SCENARIOS / "quick3.toml"
RUN = "swarm/quick3"

Quick = tuple[Path, dict[str, Any], subprocess.CompletedProcess[str]]
"""The quick run's recording, its summary and the finished ``swarm run``."""


def swarm_run(scenario: Path | str, out: Path, *extra: str, timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run(
        [
            sys.executable,
            "-m",
            "harness.cli",
            "run",
            str(scenario),
            "--out",
            str(out),
            "--summary",
            str(out.with_suffix(".json")),
            "--quiet",
            *extra,
        ],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def metadata_of(path: Path) -> dict[str, dict[str, str]]:
    with open(path, "rb") as f:
        return {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}


def messages(path: Path) -> list[tuple[str, int, bytes]]:
    with open(path, "rb") as f:
        return [(c.topic, m.log_time, m.data) for _, c, m in make_reader(f).iter_messages(log_time_order=False)]


@pytest.fixture(scope="module")
def quick(tmp_path_factory: pytest.TempPathFactory) -> Quick:
    out = tmp_path_factory.mktemp("quick") / "quick3.mcap"
    result = swarm_run(QUICK, out)
    assert result.returncode == 0, result.stderr
    return out, json.loads(out.with_suffix(".json").read_text()), result


def test_a_three_vehicle_scenario_succeeds(quick: Quick) -> None:
    _, summary, result = quick
    assert summary["success"] is True and summary["end"] == "arrived" and summary["failed"] == []
    assert "SUCCESS" in result.stdout
    assert summary["collisions"] == 0 and summary["min_separation_m"] > 5
    assert 0 < summary["time_to_success_s"] < 30 and summary["arrival_spread_s"] < 3
    assert summary["max_speed_mps"] < 3.0 * 1.35  # the policy's 3 m/s and the velocity loop's overshoot
    assert summary["smoothness_mps"] > 0 and summary["real_time_factor"] > 0
    assert summary["real_time_factor"] == pytest.approx(summary["simulated_s"] / summary["wall_s"])
    assert [v["id"] for v in summary["vehicles"]] == [0, 1, 2]
    assert all(v["final_distance_m"] <= 2.0 for v in summary["vehicles"])


def test_the_recording_is_self_contained(quick: Quick) -> None:
    out, summary, _ = quick
    with open(out, "rb") as f:
        reader = make_reader(f)
        s = reader.get_summary()
        assert s is not None
        schemas = {c.topic: s.schemas[c.schema_id] for c in s.channels.values()}
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        attachments = {a.name: a.data for a in reader.iter_attachments()}
    for topic, schema in schemas.items():
        assert schema.name, topic
        if "/mavlink/" in topic:
            assert schema.name == "mavlink.v2.frames"
        else:
            assert schema.encoding == "jsonschema" and json.loads(schema.data)["type"] == "object"
    assert schemas["/foxglove/transforms"].name == "foxglove.FrameTransforms"
    assert schemas["/foxglove/scene"].name == "foxglove.SceneUpdate"
    for i in range(3):
        for stream in ("truth", "mavlink/in", "mavlink/out"):
            assert f"{RUN}/vehicle/{i}/{stream}" in schemas
        for stream in ("state", "tick"):
            assert f"{RUN}/agent/{i}/{stream}" in schemas
    facts = RunFacts.from_metadata(metadata["run"])
    assert (facts.scenario, facts.seed, facts.clock, facts.vehicles) == ("quick3", 7, "lockstep", 3)
    assert facts.software_version == __version__
    assert json.loads(metadata["summary"]["success"]) is True
    pids = json.loads(metadata["run_facts"]["pids"])  # by process: agents/0-1 serves agent/0 and agent/1
    served = sorted(m for name in pids for m in member_names(name))
    assert served == sorted({"recorder"} | {f"{r}/{i}" for r in ("agent", "vehicle") for i in range(3)})
    assert attachments["scenario.toml"] == QUICK.read_bytes()


def test_log_times_are_simulated_time_and_payloads_decode(quick: Quick) -> None:
    out, _, _ = quick
    parser = mavlink.MAVLink(None)
    kinds = set()
    events = []
    for topic, log_time, data in messages(out):
        if "/mavlink/" in topic:
            msgs = parser.parse_buffer(data) or []
            kinds |= {m.get_type() for m in msgs}
            assert all(m.get_type() != "BAD_DATA" for m in msgs)
        elif topic.startswith(("/foxglove/", "/swarm/")):
            body = json.loads(data)
            stamps = [t["timestamp"] for t in body.get("transforms", body.get("entities", []))]
            stamps += [body["timestamp"]] if "timestamp" in body else []
            assert stamps and all(st["sec"] * 10**9 + st["nsec"] == log_time for st in stamps)
        else:
            assert json.loads(data)["t_ns"] == log_time, topic
            if topic == f"{RUN}/event":
                events.append(json.loads(data))
    assert {"HEARTBEAT", "LOCAL_POSITION_NED", "SET_POSITION_TARGET_LOCAL_NED", "COMMAND_LONG", "COMMAND_ACK"} <= kinds
    names = [(e["kind"], e["name"]) for e in events]
    assert names[0] == ("process_started", "recorder")
    assert ("timeline", "drop_payload") in names and ("timeline", "new_target") in names
    assert ("run_ended", "arrived") in names
    assert sum(kind == "process_exited" for kind, _ in names) == 6


def by_topic(path: Path, skip: tuple[str, ...] = ()) -> dict[str, list[tuple[int, bytes]]]:
    out: dict[str, list[tuple[int, bytes]]] = {}
    for topic, t, data in messages(path):
        if topic not in skip:
            out.setdefault(topic, []).append((t, data))
    return out


def assert_same_messages(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for topic in a:
        assert a[topic] == b[topic], topic


@pytest.mark.slow  # > 15 s; .ci/run runs it, plain pytest does not
def test_two_runs_record_the_same_messages_also_beside_a_cpu_burner(quick: Quick, tmp_path: Path) -> None:
    burners = [subprocess.Popen([sys.executable, "-c", "while True: pass"], start_new_session=True) for _ in range(2)]
    try:
        result = swarm_run(QUICK, tmp_path / "again.mcap")
    finally:
        for b in burners:
            stop_process(b)
    assert result.returncode == 0, result.stderr
    assert_same_messages(by_topic(quick[0]), by_topic(tmp_path / "again.mcap"))
    assert messages(quick[0]) == messages(tmp_path / "again.mcap")  # the file's order too


def test_process_groups_record_the_same_messages(quick: Quick, tmp_path: Path) -> None:
    """Whatever the grouping (the quick run's is auto's for this machine), the same recording: its
    process events name the members a group serves."""
    for group in ("1", "3"):
        out = tmp_path / f"group{group}.mcap"
        result = swarm_run(QUICK, out, "--group", group)
        assert result.returncode == 0, result.stderr
        assert_same_messages(by_topic(quick[0]), by_topic(out))
        assert messages(quick[0]) == messages(out)
    pids = json.loads(metadata_of(out)["run_facts"]["pids"])
    assert {"agents/0-2", "vehicles/0-2"} <= set(pids)


def test_auto_grouping_says_what_it_chose_and_why(quick: Quick) -> None:
    _, summary, result = quick
    first = result.stderr.splitlines()[0]
    grouping = summary["grouping"]
    assert grouping["why"] in first and grouping["size"] >= 1
    assert grouping["why"].startswith("a process each" if grouping["size"] == 1 else f"grouped by {grouping['size']}")


def test_a_bad_scenario_starts_nothing_and_names_the_problem(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(QUICK.read_text().replace("max_speed = 3.0", "max_speed = -3.0"))
    out = tmp_path / "bad.mcap"
    result = swarm_run(bad, out)
    assert result.returncode == 2
    assert f"{bad}:" in result.stderr and "agents.max_speed" in result.stderr
    assert not out.exists() and not out.with_suffix(".logs").exists()


def test_ctrl_c_mid_run_leaves_a_valid_recording_and_no_processes(tmp_path: Path) -> None:
    out = tmp_path / "interrupted.mcap"  # the paper's training case: 80 m at 1 m/s, far from done after 1 s
    proc = subprocess.Popen(
        [sys.executable, "-m", "harness.cli", "run", "training", "--out", str(out)],
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    assert proc.stderr is not None
    try:
        for line in proc.stderr:  # the first progress line: the swarm is flying
            if line.startswith("  t="):
                break
        os.killpg(proc.pid, signal.SIGINT)  # what a terminal's Ctrl-C does to the foreground group
        proc.communicate(timeout=60)
    finally:
        stop_process(proc)
    assert proc.returncode == 130
    with open(out, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count > 100
        pids = json.loads({m.name: m.metadata for m in reader.iter_metadata()}["run_facts"]["pids"])
    events = [json.loads(d) for topic, _, d in messages(out) if topic == "swarm/training/event"]
    assert sum(e["kind"] == "process_exited" for e in events) == 6
    assert [e["name"] for e in events if e["kind"] == "run_ended"] == ["interrupted"]
    for pid in pids.values():
        with pytest.raises(ProcessLookupError):
            os.killpg(pid, 0)  # neither the child nor anything it started is left


def _children(pid: int) -> list[int]:
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            if ppid == pid:
                out.append(int(entry.name))
    return out


def test_a_harness_killed_outright_leaves_no_process_and_a_valid_recording(tmp_path: Path) -> None:
    out = tmp_path / "crashed.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-m", "harness.cli", "run", "training", "--out", str(out), "--group", "1"],
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    assert proc.stderr is not None
    try:
        for line in proc.stderr:
            if line.startswith("  t="):
                break
        children = _children(proc.pid)
        assert len(children) == 7  # recorder, 3 agents, 3 vehicles
        fds = [os.pidfd_open(pid) for pid in children]
        proc.kill()  # SIGKILL: no finally, no supervisor
        proc.wait(timeout=30)
        try:
            pending = set(fds)
            while pending:  # each child's pidfd becomes readable when it exits
                ready, _, _ = select.select(list(pending), [], [], 30.0)
                assert ready, f"{len(pending)} children still running 30 s after the harness died"
                pending -= set(ready)
        finally:
            for fd in fds:
                os.close(fd)
    finally:
        stop_process(proc)
    with open(out, "rb") as f:  # the recorder finished its file on the SIGTERM the kernel sent
        summary = make_reader(f).get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count > 100


@pytest.mark.slow  # > 15 s; .ci/run runs it, plain pytest does not
def test_a_real_time_run_succeeds(tmp_path: Path) -> None:
    out = tmp_path / "rt.mcap"
    result = swarm_run(SCENARIOS / "realtime2.toml", out)
    assert result.returncode == 0, result.stderr
    summary = json.loads(out.with_suffix(".json").read_text())
    assert summary["success"] and summary["clock"] == "realtime"
    assert 0.7 < summary["real_time_factor"] < 1.3
    # one span for every figure: the start-up counts on both clocks (it once counted only on the run's)
    assert summary["real_time_factor"] == pytest.approx(summary["simulated_s"] / summary["wall_s"])


def test_agents_fly_an_exported_actor_file_and_the_recording_carries_it(tmp_path: Path) -> None:
    import torch

    from agents.learning.export import export_actor
    from agents.learning.networks import Actor
    from contracts.observation import observation_size

    torch.manual_seed(0)
    policy = tmp_path / "actor.npz"
    export_actor(Actor(observation_size(2)), policy)
    text = QUICK.read_text().replace('policy = "bundled:navigation"', f'policy = "{policy}"')
    text = text.replace("duration_s = 60.0", "duration_s = 15.0")
    scenario = tmp_path / "actor3.toml"
    scenario.write_text(text)
    out = tmp_path / "actor3.mcap"
    result = swarm_run(scenario, out)
    assert result.returncode == 0, result.stderr
    summary = json.loads(out.with_suffix(".json").read_text())
    assert summary["end"] == "duration" and summary["max_speed_mps"] > 0.3  # an untrained actor moves
    with open(out, "rb") as f:
        attachments = {a.name: a.data for a in make_reader(f).iter_attachments()}
    assert attachments["policy/actor.npz"] == policy.read_bytes()


def _gate(path: Path) -> tuple[dict[int, list[int]], dict[int, list[dict[str, Any]]]]:
    """Per agent: the ticks whose events say ``swarm_started``, and its states in time order."""
    started: dict[int, list[int]] = {}
    states: dict[int, list[dict[str, Any]]] = {}
    for topic, t, data in messages(path):
        role, i, kind = (topic.split("/") + ["", "", "", ""])[2:5]
        if role == "agent" and kind == "tick" and "swarm_started" in json.loads(data)["events"]:
            started.setdefault(int(i), []).append(t)
        elif role == "agent" and kind == "state":
            states.setdefault(int(i), []).append(json.loads(data))
    return started, {i: sorted(s, key=lambda s: s["t_ns"]) for i, s in states.items()}


def test_in_lockstep_no_agent_flies_off_before_the_swarm_started(quick: Quick) -> None:
    """The start gate in lockstep: the harness says ``swarm_started`` once, to every agent, at the
    tick after every agent flew (the mission start); before it no agent commands a velocity."""
    path, summary, _ = quick
    started, states = _gate(path)
    release = round(summary["mission_start_s"] * 1e9) + 100_000_000
    assert started == {i: [release] for i in range(3)}
    for i, seen in states.items():
        assert all(s["command"] == [0.0, 0.0] for s in seen if s["t_ns"] < release), f"agent {i} flew off early"
        assert not any(s.get("holding") for s in seen if s["t_ns"] >= release)


def test_in_lockstep_the_early_agents_hover_until_the_late_one_flies(tmp_path: Path) -> None:
    """One vehicle's link loses every frame for its first 4 s, so it takes off seconds late (as
    firmware does after its pre-arm checks): the others hover (``holding``, no velocity) until the
    tick after it flies, and then all start at once."""
    out = tmp_path / "gate.mcap"
    result = swarm_run(SCENARIOS / "start_gate3.toml", out)
    assert result.returncode == 0, result.stderr
    summary = json.loads(out.with_suffix(".json").read_text())
    started, states = _gate(out)
    release = round(summary["mission_start_s"] * 1e9) + 100_000_000
    assert started == {i: [release] for i in range(3)}
    first_flying = {i: next(s["t_ns"] for s in seen if s["phase"] == "flying") for i, seen in states.items()}
    assert first_flying[2] - max(first_flying[0], first_flying[1]) > 2_000_000_000  # seconds late
    for i in (0, 1):
        held = [s for s in states[i] if s.get("holding")]
        assert held and all(s["command"] == [0.0, 0.0] for s in held)
        assert held[-1]["t_ns"] == release - 100_000_000  # held up to the release, not a tick longer
    assert summary["success"]
