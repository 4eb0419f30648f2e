"""MAVFTP (https://mavlink.io/en/services/ftp.html), read-only, for what ground stations fetch.

ArduPilot serves its parameters as a virtual file, ``@PARAM/param.pck`` (``?withdefaults=1``
adds each parameter's default), which MAVProxy and QGroundControl download in one burst instead
of a PARAM_VALUE per parameter. This server offers that file in the ArduPilot persona, and
nothing else in either persona: any other path is not found, and writing is refused, so a
ground station falls back at once (PX4's SITL has no @PARAM either).

A request is one FILE_TRANSFER_PROTOCOL payload: a 12-byte header (sequence, session, opcode,
size, request opcode, burst complete, padding, offset) and up to 239 bytes of data; the answer is
an ACK or a NAK with sequence + 1.
"""

from __future__ import annotations

import errno
import struct
import zlib
from collections.abc import Callable, Iterable
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from vehicles.autopilot.param_tables import INT8, INT16, INT32, REAL32, ParamSpec

M = mavlink
HEADER = struct.Struct("<HBBBBBBI")
MAX_DATA = 239
PAYLOAD = 251

OP_TERMINATE, OP_RESET, OP_LIST, OP_OPEN_RO, OP_READ = 1, 2, 3, 4, 5
OP_CREATE, OP_WRITE, OP_REMOVE, OP_MKDIR, OP_RMDIR, OP_OPEN_WO, OP_TRUNCATE, OP_RENAME = range(6, 14)
OP_CRC32, OP_BURST_READ = 14, 15
ACK, NAK = 128, 129
ERR_FAIL, ERR_ERRNO, ERR_SIZE, ERR_SESSION, ERR_NO_SESSIONS, ERR_EOF, ERR_UNKNOWN = 1, 2, 3, 4, 5, 6, 7
ERR_PROTECTED = 9
WRITES = {OP_CREATE, OP_WRITE, OP_REMOVE, OP_MKDIR, OP_RMDIR, OP_OPEN_WO, OP_TRUNCATE, OP_RENAME}
PARAM_FILE = "@PARAM/param.pck"
SESSION_IDLE_S = 3.0
"""An open session left idle this long may be replaced by a new open (a client that went away)."""

PCK_TYPES = {INT8: (1, "<b"), INT16: (2, "<h"), INT32: (3, "<i"), REAL32: (4, "<f")}
MAGIC, MAGIC_DEFAULTS = 0x671B, 0x671C


def pack_params(values: Iterable[tuple[ParamSpec, float, float]], with_defaults: bool) -> bytes:
    """ArduPilot's param.pck: a header, then each parameter as type, name (the part not shared
    with the previous name) and value (and default, when it differs), little-endian."""
    entries = list(values)
    out = bytearray(struct.pack("<HHH", MAGIC_DEFAULTS if with_defaults else MAGIC, len(entries), len(entries)))
    last = b""
    for spec, value, default in entries:
        name = spec.name.encode()
        common = 0
        while common < min(len(name) - 1, len(last), 15) and name[common] == last[common]:
            common += 1
        kind, fmt = PCK_TYPES[spec.kind]
        differs = with_defaults and value != default
        suffix = name[common:]
        out += bytes([kind | (0x10 if differs else 0), ((len(suffix) - 1) << 4) | common]) + suffix
        out += struct.pack(fmt, _typed(fmt, value))
        if differs:
            out += struct.pack(fmt, _typed(fmt, default))
        last = name
    return bytes(out)


def _typed(fmt: str, value: float) -> float | int:
    return value if fmt == "<f" else int(value)


@dataclass
class Session:
    id: int
    data: bytes
    last_ns: int


class FtpServer:
    """The files of one vehicle and its one session (ArduPilot keeps one too)."""

    def __init__(self, files: Callable[[str], bytes | None], send: Callable[[bytes], None]) -> None:
        """``files(path)``: the content of a path, or None when there is none; ``send(payload)``
        sends one FILE_TRANSFER_PROTOCOL payload back to the requester."""
        self.files = files
        self.send = send
        self.session: Session | None = None
        self.refused = 0
        """Requests answered with a NAK."""

    def handle(self, payload: bytes, now_ns: int) -> None:
        if len(payload) < HEADER.size:
            self.refused += 1
            return
        seq, session, opcode, size, _, _, _, offset = HEADER.unpack_from(payload)
        data = payload[HEADER.size : HEADER.size + min(size, MAX_DATA)]
        reply = _Reply(self, seq, session, opcode, offset)
        if opcode in WRITES:
            return reply.nak(ERR_PROTECTED)
        handler = {
            OP_TERMINATE: self._terminate,
            OP_RESET: self._reset,
            OP_LIST: self._list,
            OP_OPEN_RO: self._open,
            OP_READ: self._read,
            OP_BURST_READ: self._burst,
            OP_CRC32: self._crc,
        }.get(opcode)
        if handler is None:
            return reply.nak(ERR_UNKNOWN)
        handler(reply, data, size, now_ns)

    def _terminate(self, r: _Reply, data: bytes, size: int, now_ns: int) -> None:
        if self.session is None or self.session.id != r.session:
            return r.nak(ERR_SESSION)
        self.session = None
        r.ack()

    def _reset(self, r: _Reply, data: bytes, size: int, now_ns: int) -> None:
        self.session = None
        r.ack()

    def _list(self, r: _Reply, data: bytes, size: int, now_ns: int) -> None:
        path = _path(data).rstrip("/")
        entries = {"": [b"D@PARAM"], "@PARAM": []}.get(path)
        param = self.files(PARAM_FILE)
        if path == "@PARAM" and param is not None:
            entries = [b"Fparam.pck\t%d" % len(param)]
        if entries is None:
            return r.nak(ERR_ERRNO, errno.ENOENT)
        if r.offset >= len(entries):
            return r.nak(ERR_EOF)
        r.ack(b"\0".join(entries[r.offset :]) + b"\0")

    def _open(self, r: _Reply, data: bytes, size: int, now_ns: int) -> None:
        content = self.files(_path(data))
        if content is None:
            return r.nak(ERR_ERRNO, errno.ENOENT)
        busy = self.session
        if busy is not None and busy.id != r.session and now_ns - busy.last_ns < SESSION_IDLE_S * 1e9:
            return r.nak(ERR_NO_SESSIONS)
        self.session = Session(r.session, content, now_ns)
        r.ack(struct.pack("<I", len(content)))

    def _open_session(self, r: _Reply, now_ns: int) -> Session | None:
        s = self.session
        if s is None or s.id != r.session:
            r.nak(ERR_SESSION)
            return None
        s.last_ns = now_ns
        return s

    def _read(self, r: _Reply, data: bytes, size: int, now_ns: int) -> None:
        s = self._open_session(r, now_ns)
        if s is None:
            return
        if r.offset >= len(s.data):
            return r.nak(ERR_EOF)
        r.ack(s.data[r.offset : r.offset + min(size or MAX_DATA, MAX_DATA)])

    def _burst(self, r: _Reply, data: bytes, size: int, now_ns: int) -> None:
        """Every chunk from the offset to the end; the last marked burst complete, then an EOF
        NAK if that chunk was full (so the client knows the file ended)."""
        s = self._open_session(r, now_ns)
        if s is None:
            return
        chunk = min(size or MAX_DATA, MAX_DATA)
        offsets = list(range(r.offset, len(s.data), chunk))
        for i, at in enumerate(offsets):
            piece = s.data[at : at + chunk]
            r.ack(piece, offset=at, burst_complete=i == len(offsets) - 1, step=i)
        if not offsets or len(s.data) - offsets[-1] == chunk:
            r.nak(ERR_EOF, offset=len(s.data), burst_complete=True, step=len(offsets))

    def _crc(self, r: _Reply, data: bytes, size: int, now_ns: int) -> None:
        content = self.files(_path(data))
        if content is None:
            return r.nak(ERR_ERRNO, errno.ENOENT)
        r.ack(struct.pack("<I", zlib.crc32(content) & 0xFFFFFFFF))


@dataclass
class _Reply:
    server: FtpServer
    seq: int
    session: int
    opcode: int
    offset: int

    def ack(self, data: bytes = b"", offset: int | None = None, burst_complete: bool = False, step: int = 0) -> None:
        self._send(ACK, data, offset, burst_complete, step)

    def nak(
        self,
        error: int,
        errno_value: int | None = None,
        offset: int | None = None,
        burst_complete: bool = False,
        step: int = 0,
    ) -> None:
        self.server.refused += 1
        data = bytes([error]) if errno_value is None else bytes([error, errno_value])
        self._send(NAK, data, offset, burst_complete, step)

    def _send(self, code: int, data: bytes, offset: int | None, burst_complete: bool, step: int) -> None:
        at = self.offset if offset is None else int(offset)
        seq = (self.seq + 1 + step) & 0xFFFF
        head = HEADER.pack(seq, self.session, code, len(data), self.opcode, int(burst_complete), 0, at)
        self.server.send((head + data).ljust(PAYLOAD, b"\0"))


def _path(data: bytes) -> str:
    return data.split(b"\0", 1)[0].decode("ascii", errors="replace")


__all__ = ["PARAM_FILE", "FtpServer", "pack_params"]
