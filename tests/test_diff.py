"""swarm diff: counts, order, fields with tolerance, ignorable fields, MAVLink fields, reports."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import pytest

from harness.cli.main import main
from harness.recording.diff import DEFAULT_IGNORE, Difference, Tolerance, diff, flatten
from harness.recording.writer import McapWriter
from tests.recordings import PREFIX, copy_changed, frames, json_bytes, position, write_swarm_file

TRUTH = f"{PREFIX}/vehicle/0/truth"
LINK = f"{PREFIX}/vehicle/0/mavlink/out"


@pytest.fixture
def a(tmp_path: Path) -> Path:
    path = tmp_path / "a.mcap"
    write_swarm_file(path)
    return path


def changed(source: Path, target: Path, topic: str, t_ns: int, edit: Callable[[bytes], bytes]) -> Path:
    """A copy of ``source`` whose message on ``topic`` at ``t_ns`` went through ``edit``."""
    copy_changed(source, target, lambda tp, t, data: edit(data) if (tp, t) == (topic, t_ns) else data)
    return target


def shift_x(dx: float) -> Callable[[bytes], bytes]:
    def edit(data: bytes) -> bytes:
        truth = json.loads(data)
        truth["position"][0] += dx
        return json_bytes(truth)

    return edit


def test_tolerance_is_the_larger_of_absolute_and_relative() -> None:
    tol = Tolerance(abs_tol=0.01, rel_tol=0.1)
    assert tol.close(0.0, 0.01) and not tol.close(0.0, 0.0101)
    assert tol.close(100.0, 109.0) and not tol.close(100.0, 112.0)  # 0.1 * max(|a|, |b|)
    assert tol.close(float("nan"), float("nan")) and not tol.close(0.0, float("nan"))


def test_a_file_equals_its_copy(a: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    b = tmp_path / "b.mcap"
    copy_changed(a, b, lambda topic, t, data: data)
    assert diff(a, b).equal
    assert main(["diff", str(a), str(b)]) == 0
    assert "EQUAL" in capsys.readouterr().out


def test_a_field_beyond_tolerance_is_reported_with_its_path(
    a: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    b = changed(a, tmp_path / "b.mcap", TRUTH, 500_000_000, shift_x(0.01))
    result = diff(a, b)
    (d,) = result.differences
    assert (d.kind, d.topic, d.index, d.time_ns, d.field) == ("field", "vehicle/0/truth", 5, 500_000_000, "position[0]")
    assert d.b - d.a == pytest.approx(0.01)
    assert result.topics["vehicle/0/truth"].differing == 1 and result.topics["clock"].differing == 0
    assert main(["diff", str(a), str(b)]) == 1
    assert "vehicle/0/truth #5 @ 0.500 s position[0]:" in capsys.readouterr().out


def test_a_field_within_tolerance_is_equal(a: Path, tmp_path: Path) -> None:
    b = changed(a, tmp_path / "b.mcap", TRUTH, 500_000_000, shift_x(1e-9))
    assert diff(a, b).equal
    assert not diff(a, b, Tolerance(abs_tol=0.0, rel_tol=0.0)).equal


def test_integers_strings_and_shapes_must_match_exactly(a: Path, tmp_path: Path) -> None:
    def edit(data: bytes) -> bytes:
        truth = json.loads(data)
        truth.update(mode="HOLD", velocity=[1.0, 0.0], t_ns=truth["t_ns"] + 1)
        return json_bytes(truth)

    b = changed(a, tmp_path / "b.mcap", TRUTH, 0, edit)
    fields = {d.field: (d.a, d.b) for d in diff(a, b, Tolerance(abs_tol=10.0)).differences}
    assert fields == {
        "mode": ("OFFBOARD", "HOLD"),
        "t_ns": (0, 1),
        "velocity.len": (3, 2),
        "velocity[2]": (0.0, "<missing>"),
    }


def test_ignored_fields_and_topics_are_skipped(a: Path, tmp_path: Path) -> None:
    b = changed(a, tmp_path / "b.mcap", TRUTH, 500_000_000, shift_x(1.0))
    assert not diff(a, b).equal
    assert diff(a, b, ignore=("vehicle/*/truth:position*",)).equal
    result = diff(a, b, ignore=("vehicle/*",))
    assert result.equal and result.ignored == 2


def test_counts_times_and_missing_topics_are_differences(a: Path, tmp_path: Path) -> None:
    short, late = tmp_path / "short.mcap", tmp_path / "late.mcap"
    write_swarm_file(short, ticks=19)

    def extra(rec: McapWriter) -> None:
        rec.channel(f"{PREFIX}/event", "swarm.Event", {"type": "object"})
        rec.write_json(f"{PREFIX}/event", 0, {"t_ns": 0})

    write_swarm_file(late, extra=extra)
    kinds = {(d.kind, d.topic) for d in diff(a, short).differences}
    assert kinds == {("count", "clock"), ("count", "vehicle/0/truth"), ("count", "vehicle/0/mavlink/out")}
    assert {(d.kind, d.topic, d.a, d.b) for d in diff(a, late).differences} == {("topic", "event", 0, 1)}


def test_mavlink_payloads_are_compared_field_by_field(a: Path, tmp_path: Path) -> None:
    def edit(_: bytes) -> bytes:
        return frames(position(300, 1.5 + 0.25))  # tick 3's x was 1.5

    b = changed(a, tmp_path / "b.mcap", LINK, 300_000_000, edit)
    (d,) = diff(a, b).differences
    assert d.field == "frames[0].LOCAL_POSITION_NED.x" and (d.a, d.b) == (1.5, 1.75)


def test_metadata_is_compared_and_run_to_run_facts_are_ignored(tmp_path: Path) -> None:
    def facts(host: str, seed: str) -> Callable[[McapWriter], None]:

        def extra(rec: McapWriter) -> None:
            rec.metadata("run_facts", {"host": host})
            rec.metadata("summary", {"wall_s": host, "success": "true", "seed": seed})

        return extra

    a, b, c = tmp_path / "a.mcap", tmp_path / "b.mcap", tmp_path / "c.mcap"
    write_swarm_file(a, extra=facts("one", "1"))
    write_swarm_file(b, extra=facts("two", "1"))
    write_swarm_file(c, extra=facts("one", "2"))
    assert diff(a, b).equal
    assert [(d.topic, d.field) for d in diff(a, c).differences] == [("metadata/summary", "seed")]
    assert "metadata/run_facts" in DEFAULT_IGNORE


def test_the_full_diff_file_holds_every_difference(a: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    b = tmp_path / "b.mcap"
    write_swarm_file(b, x0=1.0)
    out = tmp_path / "full.jsonl"
    assert main(["diff", str(a), str(b), "--full-diff", str(out)]) == 1
    lines = [json.loads(line) for line in out.read_text().splitlines()]
    assert len(lines) == 40  # every truth position and every LOCAL_POSITION_NED x
    assert {line["kind"] for line in lines} == {"field"}
    report = capsys.readouterr().out
    assert "... and 20 more" in report and "DIFFERENT: 40 differences in 2 topics" in report


def test_flatten_names_nested_fields() -> None:
    assert flatten({"a": [1, {"b": 2.0}], "c": {"d": "x"}}) == {"a.len": 2, "a[0]": 1, "a[1].b": 2.0, "c.d": "x"}


def test_a_mavlink_field_of_bytes_is_shown_in_the_report() -> None:
    """A decoded frame's bytes field (a PARAM_EXT value, a payload) differs: the report's line
    shows it as the full diff file does, and does not fail."""
    d = Difference("field", "vehicle/0/mavlink/out", 3, 300_000_000, "frames[0].X.payload", bytearray(b"ab"), b"ac")
    assert "bytearray(b'ab')" in d.describe() and "b'ac'" in d.describe()
