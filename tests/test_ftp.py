"""MAVFTP: ArduPilot's @PARAM/param.pck downloaded as MAVProxy downloads it, decoded by MAVProxy's
own decoder; everything else refused at once, so that a ground station falls back."""

from __future__ import annotations

import errno
import struct

import pytest
from MAVProxy.modules.lib.param_ftp import ftp_param_decode
from pymavlink.dialects.v20 import common as mavlink

from tests.sim import SimVehicle
from vehicles.autopilot.ftp import ACK, ERR_EOF, ERR_ERRNO, ERR_PROTECTED, ERR_SESSION, ERR_UNKNOWN, HEADER, NAK

M = mavlink
OPEN_RO, READ, BURST, TERMINATE, RESET, LIST, CRC32, WRITE = 4, 5, 15, 1, 2, 3, 14, 7

Reply = tuple[int, int, int, int, int, bytes]
"""(opcode, size, req_opcode, burst_complete, offset, data)"""


def param_file(sim: SimVehicle) -> bytes:
    """The vehicle's @PARAM/param.pck (ArduPilot's: the persona must have one)."""
    data = sim.vehicle.params._ftp_file("@PARAM/param.pck")
    assert data is not None
    return data


def request(
    sim: SimVehicle,
    seq: int,
    opcode: int,
    data: bytes = b"",
    session: int = 3,
    offset: int = 0,
    size: int | None = None,
) -> list[Reply]:
    """Send one FTP request; returns the replies as (opcode, size, req_opcode, burst_complete,
    offset, data)."""
    size = len(data) if size is None else size
    payload = (HEADER.pack(seq, session, opcode, size, 0, 0, 0, offset) + data).ljust(251, b"\0")
    sim.sent.clear()
    sim.deliver(sim.client.file_transfer_protocol_encode(0, 1, 1, payload))
    out: list[Reply] = []
    for m in sim.sent:
        if m.get_type() != "FILE_TRANSFER_PROTOCOL":
            continue
        assert (m.target_system, m.target_component) == (255, 190)
        raw = bytes(m.payload)
        rseq, rsession, op, rsize, req, burst, _, roffset = HEADER.unpack_from(raw)
        assert rsession == session and req == opcode and rseq >= seq + 1
        out.append((op, rsize, req, burst, roffset, raw[HEADER.size : HEADER.size + rsize]))
    return out


def download(sim: SimVehicle, path: bytes) -> bytes:
    """MAVProxy's sequence: open read-only, one burst read, terminate."""
    opened = request(sim, 1, OPEN_RO, path)
    assert opened[0][0] == ACK, opened
    (size,) = struct.unpack("<I", opened[0][5])
    replies = request(sim, 2, BURST, size=239)
    data = b"".join(r[5] for r in replies if r[0] == ACK)
    assert replies[-1][3] == 1 and len(data) == size
    assert request(sim, 10, TERMINATE)[0][0] == ACK
    return data


def test_ardupilot_param_pck_decodes_with_mavproxy() -> None:
    sim = SimVehicle("ardupilot")
    sim.deliver(sim.client.param_set_encode(1, 1, b"WPNAV_SPEED", 500.0, M.MAV_PARAM_TYPE_REAL32))
    decoded = ftp_param_decode(download(sim, b"@PARAM/param.pck?withdefaults=1"))
    assert decoded is not None
    params = {name.decode(): value for name, value, _ in decoded.params}
    defaults = {name.decode(): value for name, value, _ in decoded.defaults}
    assert len(params) == len(sim.vehicle.params)
    assert params["WPNAV_SPEED"] == 500.0 and defaults["WPNAV_SPEED"] == 1200.0
    assert params["RTL_ALT"] == 1500 and params["ANGLE_MAX"] == 3500 and params["FENCE_ENABLE"] == 0
    types = {name.decode(): ptype for name, _, ptype in decoded.params}
    assert (types["WPNAV_SPEED"], types["ANGLE_MAX"], types["RTL_ALT"], types["FENCE_ENABLE"]) == (4, 2, 3, 1)
    plain = ftp_param_decode(download(sim, b"@PARAM/param.pck"))
    assert plain is not None and plain.defaults is None and len(plain.params) == len(params)


def test_a_long_file_comes_in_several_chunks_and_ends_with_eof() -> None:
    sim = SimVehicle("ardupilot")
    opened = request(sim, 1, OPEN_RO, b"@PARAM/param.pck")
    (size,) = struct.unpack("<I", opened[0][5])
    replies = request(sim, 2, BURST, size=64)
    acks = [r for r in replies if r[0] == ACK]
    assert [r[4] for r in acks] == list(range(0, size, 64)) and size > 64
    assert [r[3] for r in acks] == [0] * (len(acks) - 1) + [1]
    assert request(sim, 5, READ, offset=size, size=239)[0][:2] == (NAK, 1)
    assert request(sim, 6, READ, offset=size, size=239)[0][5] == bytes([ERR_EOF])
    assert request(sim, 7, READ, offset=0, size=10)[0][5] == param_file(sim)[:10]


@pytest.mark.parametrize("persona", ["px4", "ardupilot"])
def test_other_paths_are_not_found_and_writes_refused(persona: str) -> None:
    """What makes MAVProxy fall back to PARAM_REQUEST_LIST at once (PX4 has no @PARAM)."""
    sim = SimVehicle(persona)
    missing = b"@PARAM/param.pck" if persona == "px4" else b"@SYS/threads.txt"
    assert request(sim, 1, OPEN_RO, missing) == [(NAK, 2, OPEN_RO, 0, 0, bytes([ERR_ERRNO, errno.ENOENT]))]
    assert request(sim, 2, WRITE, b"x")[0][5] == bytes([ERR_PROTECTED])
    assert request(sim, 3, 99)[0][5] == bytes([ERR_UNKNOWN])
    assert request(sim, 4, READ, size=10)[0][5] == bytes([ERR_SESSION])  # no session open
    assert request(sim, 5, RESET)[0][0] == ACK


def test_listing_and_crc() -> None:
    import zlib

    sim = SimVehicle("ardupilot")
    assert request(sim, 1, LIST, b"/")[0][5] == b"D@PARAM\0"
    entry = request(sim, 2, LIST, b"@PARAM")[0][5]
    size = len(param_file(sim))
    assert entry == b"Fparam.pck\t%d\0" % size
    crc = request(sim, 3, CRC32, b"@PARAM/param.pck")[0][5]
    assert struct.unpack("<I", crc)[0] == zlib.crc32(param_file(sim))


def test_a_short_or_garbage_request_is_counted_and_harmless() -> None:
    sim = SimVehicle("ardupilot")
    sim.vehicle.params.ftp.handle(b"\x01\x02", 0)
    sim.vehicle.params.ftp.handle(bytes(251), 0)  # opcode 0: unknown
    assert sim.vehicle.params.ftp.refused == 2 and not sim.vehicle.handler_errors
