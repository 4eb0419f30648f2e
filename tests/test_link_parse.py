"""The link's frame cutter (``vehicles.mavlink.link.v2_frames``) makes of every datagram exactly what
pymavlink's byte-by-byte parser makes of it: the same messages, the same refusals and counts,
signed or not, whatever garbage, truncation or MAVLink 1 frame it holds."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as M

from vehicles.mavlink import signing
from vehicles.mavlink.link import MAX_FRAMES, MavlinkLink, v2_frames

KEY = bytes(range(32))


class BytewiseLink(MavlinkLink):
    """The reference: every datagram through pymavlink's byte-by-byte parser."""

    def _parse(self, data: bytes) -> list[M.MAVLink_message]:
        try:
            msgs = self._parse_bytes(data)
        except Exception:  # noqa: BLE001 - as the link itself
            self.stats.bad += 1
            return []
        return self._sort(msgs)


def _link(cls: type[MavlinkLink], signed: bool, exclusive: bool) -> MavlinkLink:
    link = cls(1, 1, ("127.0.0.1", 0), ("127.0.0.1", 9), exclusive_system=7 if exclusive else None)
    if signed:
        signing.enable(link.mav, KEY, signing.timestamp(0))
    return link


def _sender(system: int, signed: bool) -> M.MAVLink:
    mav = M.MAVLink(None, srcSystem=system, srcComponent=191)
    if signed:
        signing.enable(mav, KEY, signing.timestamp(1_000_000_000))
    return mav


def _frames(system: int, signed: bool, count: int, v1: bool) -> bytes:
    mav = _sender(system, signed)
    out = b""
    for k in range(count):
        msg = [
            mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0),
            mav.set_position_target_local_ned_encode(k, 1, 1, 1, 3527, 0, 0, 0, 1.0, -2.0, 0.5, 0, 0, 0, 0, 0),
            mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0),
            mav.param_set_encode(1, 1, b"MPC_XY_VEL_MAX", 4.0, M.MAV_PARAM_TYPE_REAL32),
        ][k % 4]
        out += msg.pack(mav, force_mavlink1=v1)
        mav.seq = (mav.seq + 1) % 256
    return out


_PIECE = st.one_of(
    st.builds(_frames, st.sampled_from([7, 7, 3]), st.booleans(), st.integers(1, 6), st.just(False)),
    st.builds(_frames, st.just(7), st.just(False), st.integers(1, 2), st.just(True)),
    st.binary(max_size=40),
)


@st.composite
def datagrams(draw: st.DrawFn) -> bytes:
    data = b"".join(draw(st.lists(_PIECE, min_size=1, max_size=5)))
    if data and draw(st.booleans()):
        at = draw(st.integers(0, len(data) - 1))
        data = data[:at] + bytes([data[at] ^ draw(st.integers(1, 255))]) + data[at + 1 :]
    if data and draw(st.booleans()):
        data = data[: draw(st.integers(0, len(data)))]
    return data


def _outcome(link: MavlinkLink, data: bytes) -> tuple:
    msgs = link._parse(data)
    mav = link.mav
    counters = (mav.total_packets_received, mav.total_receive_errors, mav.total_bytes_received)
    return [(m.get_type(), bytes(m.get_msgbuf())) for m in msgs], dict(vars(link.stats)), counters


@settings(max_examples=400, deadline=None)
@given(st.lists(datagrams(), min_size=1, max_size=4), st.booleans(), st.booleans())
def test_the_cutter_parses_every_datagram_as_pymavlink_does(batch: list[bytes], signed: bool, exclusive: bool) -> None:
    fast, reference = _link(MavlinkLink, signed, exclusive), _link(BytewiseLink, signed, exclusive)
    try:
        for data in batch:  # in sequence: signing's replay state carries from one to the next
            assert _outcome(fast, data) == _outcome(reference, data)
    finally:
        fast.close()
        reference.close()


def test_clean_frames_take_the_cutter_and_anything_else_does_not() -> None:
    clean = _frames(7, False, 3, v1=False)
    cut = v2_frames(clean, MAX_FRAMES)
    assert cut is not None
    frames, more = cut
    assert b"".join(frames) == clean and not more
    assert v2_frames(clean[:-1], MAX_FRAMES) is None  # truncated
    assert v2_frames(b"\x00" + clean, MAX_FRAMES) is None  # garbage first
    assert v2_frames(_frames(7, False, 1, v1=True), MAX_FRAMES) is None  # MAVLink 1
    signed = v2_frames(_frames(7, True, 2, v1=False), MAX_FRAMES)
    assert signed is not None and len(signed[0]) == 2  # signed: 13 bytes more each


@pytest.mark.parametrize("extra", [0, 1])
def test_a_datagram_of_more_than_max_frames_counts_one_drop(extra: int) -> None:

    data = _frames(7, False, MAX_FRAMES + extra, v1=False)
    for cls in (MavlinkLink, BytewiseLink):
        with _link(cls, signed=False, exclusive=False) as link:
            assert len(link._parse(data)) == MAX_FRAMES
            assert link.stats.dropped_frames == extra
