"""MCAP recordings: schemas, simulated time, metadata and attachments, determinism, recovery."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest
from mcap.reader import McapReader, make_reader

from contracts.messages import canonical_json
from harness.recording.writer import McapWriter, read_records, recover

STATE_SCHEMA = {"type": "object", "properties": {"x": {"type": "number"}, "t": {"type": "integer"}}}


def write_run(path: Path, messages: int = 300, chunk_size: int = 4096) -> None:
    with McapWriter(path, chunk_size=chunk_size) as rec:
        rec.metadata("run", {"seed": "7", "clock": "lockstep"})
        rec.attach("scenario.toml", "application/toml", b'name = "t"\n')
        for topic in ("swarm/r1/vehicle/0/truth", "swarm/r1/vehicle/1/truth"):
            rec.channel(topic, "swarm.VehicleTruth", STATE_SCHEMA)
        for k in range(messages):
            t = k * 100_000_000
            rec.write_json("swarm/r1/vehicle/0/truth", t, {"x": k * 0.5, "t": t})
            rec.write_json("swarm/r1/vehicle/1/truth", t, {"x": -k * 0.5, "t": t})


def message_count(reader: McapReader) -> int:
    """The message count in the file's summary, which it must have."""
    summary = reader.get_summary()
    assert summary is not None and summary.statistics is not None
    return summary.statistics.message_count


def test_reads_back_with_schemas_metadata_and_attachments(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    write_run(path)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == 600
        assert {c.topic for c in summary.channels.values()} == {"swarm/r1/vehicle/0/truth", "swarm/r1/vehicle/1/truth"}
        assert all(s.encoding == "jsonschema" and s.name == "swarm.VehicleTruth" for s in summary.schemas.values())
        times = [m.log_time for _, _, m in reader.iter_messages(topics=["swarm/r1/vehicle/0/truth"])]
        assert times == [k * 100_000_000 for k in range(300)]
        assert [m.name for m in reader.iter_metadata()] == ["run"]
        assert next(reader.iter_metadata()).metadata == {"seed": "7", "clock": "lockstep"}
        assert [a.name for a in reader.iter_attachments()] == ["scenario.toml"]
        header = reader.get_header()
        assert header.profile == "swarm" and header.library.startswith("swarm-harness")


def test_same_messages_same_bytes(tmp_path: Path) -> None:
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    write_run(a)
    write_run(b)
    assert hashlib.sha256(a.read_bytes()).digest() == hashlib.sha256(b.read_bytes()).digest()


def test_canonical_json_ignores_key_order() -> None:
    assert canonical_json({"b": 1, "a": [1.5, None]}) == b'{"a":[1.5,null],"b":1}'


@pytest.mark.parametrize("fraction", [1 / 3, 2 / 3, 0.999])
def test_a_killed_writer_is_recovered(tmp_path: Path, fraction: float) -> None:
    full, cut, fixed = tmp_path / "full.mcap", tmp_path / "cut.mcap", tmp_path / "fixed.mcap"
    write_run(full, messages=2000)
    data = full.read_bytes()
    cut.write_bytes(data[: int(len(data) * fraction)])  # what a SIGKILL mid-run leaves
    readable = sum(1 for r in read_records(cut) if type(r).__name__ == "Message")
    assert 0 < readable <= 4000  # a cut in the summary section loses no message
    report = recover(cut, fixed)
    assert not report.complete and report.messages == readable and report.channels == 2
    assert report.metadata == 1 and report.attachments == 1
    with open(fixed, "rb") as f:
        reader = make_reader(f)
        assert message_count(reader) == readable
        first = [m.log_time for _, _, m in reader.iter_messages(topics=["swarm/r1/vehicle/1/truth"])]
    assert first == sorted(first) and first[0] == 0


def test_a_file_cut_inside_its_header_recovers_to_an_empty_valid_file(tmp_path: Path) -> None:
    full, cut, fixed = tmp_path / "full.mcap", tmp_path / "cut.mcap", tmp_path / "fixed.mcap"
    write_run(full)
    cut.write_bytes(full.read_bytes()[:5])
    assert recover(cut, fixed).messages == 0
    with open(fixed, "rb") as f:
        assert message_count(make_reader(f)) == 0


def test_recovering_a_complete_file_keeps_everything(tmp_path: Path) -> None:
    full, copy = tmp_path / "full.mcap", tmp_path / "copy.mcap"
    write_run(full)
    report = recover(full, copy)
    assert report.complete and report.messages == 600


def _many_chunks(path: Path) -> McapWriter:
    """300 channels, 40 chunks ended by flush and some by size: what a long run's recorder writes."""
    w = McapWriter(path, chunk_size=64 * 1024)
    topics = [f"swarm/r/vehicle/{i}/truth" for i in range(300)]
    for t in topics:
        w.channel(t, "truth", {"type": "object"})
    for chunk in range(40):
        for k, t in enumerate(topics):
            w.write(t, chunk * 500_000_000 + k, canonical_json({"t": chunk, "k": k, "pad": "x" * (k % 50)}))
        w.flush()
    return w


def test_spilled_chunk_indexes_write_the_same_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The writer keeps no chunk index in memory once its chunk is written (``SpilledIndex``: its
    record in a spill file): the file is byte for byte the one the library writes from its
    indexes, and reads back whole."""
    from harness.recording.writer import SpilledIndex

    spilled = _many_chunks(tmp_path / "spilled.mcap")
    kept = spilled._chunk_indexes
    assert len(kept) >= 40 and all(isinstance(c, SpilledIndex) for c in kept)
    spilled.close()
    monkeypatch.setattr(McapWriter, "_spill_indexes", lambda self: None)
    plain = _many_chunks(tmp_path / "plain.mcap")
    assert not any(isinstance(c, SpilledIndex) for c in plain._chunk_indexes)
    assert len(plain._chunk_indexes[0].message_index_offsets) == 300
    plain.close()
    assert (tmp_path / "spilled.mcap").read_bytes() == (tmp_path / "plain.mcap").read_bytes()
    with open(tmp_path / "spilled.mcap", "rb") as f:
        assert sum(1 for _ in make_reader(f).iter_messages()) == 300 * 40
