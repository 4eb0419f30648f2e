"""MAVLink 2 signing: a vehicle with a key takes only signed frames (unsigned, forged and
replayed ones are refused and counted), a ground station installs or removes a key with
SETUP_SIGNING, agents sign with the scenario's key file, and a signed lockstep run is as
repeatable as any."""

from __future__ import annotations

import socket
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink

from agents.scenario import ScenarioError, parse_scenario
from contracts.errors import ConfigError, LinkTimeout
from harness.ground.gcs import vehicle_process
from harness.recording.diff import DEFAULT_IGNORE, EXACT, diff
from harness.recording.reader import Recording
from harness.run.command import RunOptions, run_scenario
from tests.sim import SimVehicle
from vehicles.mavlink import signing
from vehicles.mavlink.link import MavlinkLink

M = mavlink
KEY = bytes(range(32))
PACE2 = Path(__file__).resolve().parent.parent / "recordings" / "pace2.toml"


def _key_file(tmp_path: Path, key: bytes = KEY) -> Path:
    path = tmp_path / "swarm.key"
    path.write_text(key.hex() + "\n")
    return path


def test_a_key_file_holds_32_bytes_raw_or_as_64_hex_digits(tmp_path: Path) -> None:
    assert signing.load_key(_key_file(tmp_path)) == KEY
    raw = tmp_path / "raw.key"
    raw.write_bytes(KEY)
    assert signing.load_key(raw) == KEY
    short = tmp_path / "short.key"
    short.write_text("abcd")
    with pytest.raises(ConfigError, match="short.key: expected 32 bytes or 64 hexadecimal digits"):
        signing.load_key(short)
    with pytest.raises(ConfigError, match="cannot read"):
        signing.load_key(tmp_path / "missing.key")


class _Sender:
    """A client socket that sends frames to a link and the frames it takes."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.link = MavlinkLink(1, 1, ("127.0.0.1", 0), self.sock.getsockname())
        signing.enable(self.link.mav, KEY, signing.timestamp(0))
        self.taken: list[mavlink.MAVLink_message] = []

    def send(self, frame: bytes) -> bool:
        """Whether the link took the frame."""
        before = len(self.taken)
        self.sock.sendto(frame, self.link.address)
        assert self.link.receive_one(self.taken.append, 2.0)
        return len(self.taken) > before

    def close(self) -> None:
        self.link.close()
        self.sock.close()


def _client(key: bytes | None, stamp: int = signing.timestamp(0) + 1) -> mavlink.MAVLink:
    mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
    if key is not None:
        signing.enable(mav, key, stamp)
    return mav


def _command(mav: mavlink.MAVLink) -> bytes:
    return mav.command_long_encode(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0).pack(mav)


def test_a_signing_link_refuses_and_counts_unsigned_forged_and_replayed_frames() -> None:
    s = _Sender()
    try:
        assert not s.send(_command(_client(None)))  # unsigned
        good = _client(KEY)
        frame = _command(good)
        assert s.send(frame)
        assert not s.send(frame)  # the same frame again: a replay
        assert not s.send(_command(_client(bytes(32 * [7]))))  # another key: forged
        radio = _client(None)
        assert s.send(radio.radio_status_encode(200, 190, 50, 40, 50, 0, 0).pack(radio))  # a modem's, unsigned
        far = _client(bytes(32 * [7]), stamp=signing.timestamp(0) + 10**12)
        assert not s.send(_command(far))  # forged with a far-future timestamp ...
        assert s.send(_command(good))  # ... does not shut out the real sender
        assert s.link.stats.refused_frames == 4 and s.link.stats.bad == 0
    finally:
        s.close()


def test_setup_signing_installs_a_key_and_a_zero_key_removes_it() -> None:
    sim = SimVehicle("px4")
    try:
        sim.deliver(sim.client.setup_signing_encode(1, 1, list(KEY), signing.timestamp(0)))
        assert sim.vehicle.link.mav.signing.secret_key == KEY and "Signing enabled" in [
            m.text for m in sim.sent if m.get_type() == "STATUSTEXT"
        ]
        sim.deliver(sim.client.setup_signing_encode(2, 1, list(bytes(32 * [9])), 0))  # for another vehicle
        assert sim.vehicle.link.mav.signing.secret_key == KEY
        sim.deliver(sim.client.setup_signing_encode(1, 1, [0] * 32, 0))
        assert not signing.signing(sim.vehicle.link.mav)
    finally:
        sim.close()


@pytest.mark.parametrize("persona", ["px4", "ardupilot"])
def test_a_vehicle_booted_with_a_key_answers_only_signed_commands(tmp_path: Path, persona: str) -> None:
    with vehicle_process("--persona", persona, f"--signing-key={_key_file(tmp_path)}") as (_, gcs):
        with pytest.raises(LinkTimeout):
            gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, timeout=1.0)
        signing.enable(gcs.mav, KEY, signing.wall_timestamp())
        assert gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, timeout=3.0) == 0
        assert gcs.wait("HEARTBEAT")._signed  # what it sends is signed with the key
        replayed = _command(gcs.mav)
        gcs.send_raw(replayed)
        gcs.wait("COMMAND_ACK", 3.0)
        gcs.send_raw(replayed)
        with pytest.raises(LinkTimeout):
            gcs.wait("COMMAND_ACK", 1.0)


def test_a_scenario_names_a_key_file_and_a_bad_one_is_refused_by_field(tmp_path: Path) -> None:
    text = PACE2.read_text().replace("[agents]\n", '[agents]\nsigning_key = "swarm.key"\n')
    with pytest.raises(ScenarioError) as err:
        parse_scenario(text, "s.toml", base_dir=tmp_path)
    assert any(p.field == "agents.signing_key" and "cannot read" in p.reason for p in err.value.problems)
    _key_file(tmp_path)
    assert parse_scenario(text, "s.toml", base_dir=tmp_path).agents.signing_key == (tmp_path / "swarm.key").resolve()


def _signed_run(tmp_path: Path, name: str) -> Path:
    _key_file(tmp_path)
    text = PACE2.read_text().replace("[agents]\n", '[agents]\nsigning_key = "swarm.key"\n')
    out = tmp_path / f"{name}.mcap"
    scenario = parse_scenario(text, str(tmp_path / "s.toml"), base_dir=tmp_path)
    assert run_scenario(scenario, text, out, RunOptions(quiet=True)) == 0
    return out


@pytest.mark.slow
def test_a_signed_lockstep_run_flies_signs_every_frame_and_repeats(tmp_path: Path) -> None:
    a, b = _signed_run(tmp_path, "a"), _signed_run(tmp_path, "b")
    with Recording(a) as rec:
        summary = rec.metadata()["summary"]
        frames = [m.data for m in rec.messages() if "/mavlink/" in m.topic]
    assert summary["success"] == "true" and int(summary["refused_frames"]) == 0
    parser = M.MAVLink(None)
    parsed = [f for data in frames for f in parser.parse_buffer(data) or []]
    assert parsed and all(f.get_msgbuf()[2] & M.MAVLINK_IFLAG_SIGNED for f in parsed)
    assert "KEY" not in a.read_bytes().decode("latin-1") and KEY.hex() not in a.read_bytes().decode("latin-1")
    result = diff(a, b, EXACT, DEFAULT_IGNORE)
    assert result.equal, result.report()
