"""One vehicle's MAVLink 2 endpoint over UDP: a bound socket, a codec and the set of peers.

Like PX4 SITL it sends to a configured target (MAVSDK's ``udpin://0.0.0.0:14540+N``) and also
answers every address that talks to it (a GCS on another port, a pymavlink script), unless it is
exclusive: then only the target talks to it (lockstep, where the agent's datagrams are the
vehicle's clock), and everything else is refused and counted. Like PX4's
mavlink module it packs the frames of one moment into as few datagrams as fit (``flush``): a
system call costs more than the frames in it.
"""

from __future__ import annotations

import fcntl
import math
import select
import socket
import struct
import termios
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from vehicles.mavlink import codec

Address = tuple[str, int]
MAX_PEERS = 16
MAX_DATAGRAM = 65535
MAX_PAYLOAD = 65507
"""The largest UDP payload over IPv4."""
PACK_BYTES = 1200
"""Frames are packed into datagrams up to this size (below a 1500-byte Ethernet MTU)."""
MAX_FRAMES = 100
"""Frames taken from one datagram; the rest are dropped and counted (a 64 KB datagram of tiny
frames must not stall the vehicle: parsing alone costs about 20 us a frame)."""
RECEIVE_BUDGET_S = 0.02
"""The longest ``receive`` reads on the wall clock before the loop gets on with its update."""


_INT_RANGES = {
    f"{sign}int{bits}_t": ((0, 2**bits - 1) if sign else (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1))
    for sign in ("u", "")
    for bits in (8, 16, 32, 64)
}


def clamp_fields(msg: mavlink.MAVLink_message) -> int:
    """Clamp every integer field of ``msg`` to its MAVLink type (rounding a float), so that no
    value, however wrong, fails to pack; returns how many fields were out of range."""
    clamped = 0
    for name, kind in zip(msg.get_fieldnames(), msg.fieldtypes):
        bounds = _INT_RANGES.get(kind)
        if bounds is None:
            continue
        value = getattr(msg, name)
        array = isinstance(value, (list, tuple))
        values = list(value) if array else [value]
        fixed = [_clamp_int(v, *bounds) for v in values]
        if fixed != values:
            clamped += 1
            setattr(msg, name, fixed if array else fixed[0])
    return clamped


def pack(msg: mavlink.MAVLink_message, mav: mavlink.MAVLink) -> tuple[bytes, int]:
    """``msg`` encoded by ``mav``, and how many of its fields had to be clamped: only a message
    that does not pack as it is gets clamped (``clamp_fields``), so the hot path pays nothing."""
    try:
        return codec.encode(msg, mav), 0
    except struct.error:
        clamped = clamp_fields(msg)
        return codec.encode(msg, mav), clamped


def v2_frames(data: bytes, limit: int) -> tuple[list[bytearray], bool] | None:
    """The first ``limit`` MAVLink 2 frames of ``data``, cut by their header's length and signed
    flag, and whether bytes follow them; None when those are not whole MAVLink 2 frames (a
    MAVLink 1 frame, garbage, a truncated frame, an unknown incompat flag): the byte-by-byte
    parser then takes the datagram as it is."""
    frames: list[bytearray] = []
    i, end = 0, len(data)
    while i < end and len(frames) < limit:
        if data[i] != mavlink.PROTOCOL_MARKER_V2 or i + 3 > end or data[i + 2] & ~mavlink.MAVLINK_IFLAG_SIGNED:
            return None
        length = mavlink.HEADER_LEN_V2 + 2 + data[i + 1]
        if data[i + 2] & mavlink.MAVLINK_IFLAG_SIGNED:
            length += mavlink.MAVLINK_SIGNATURE_BLOCK_LEN
        if i + length > end:
            return None
        frames.append(bytearray(data[i : i + length]))
        i += length
    return frames, i < end


def _clamp_int(v: float, lo: int, hi: int) -> int:
    if isinstance(v, int) and lo <= v <= hi:
        return v
    if not math.isfinite(v):
        return 0 if v != v else (hi if v > 0 else lo)
    return max(lo, min(hi, int(round(v))))


@dataclass
class LinkStats:
    received: int = 0
    sent: int = 0
    bad: int = 0
    """Frames that failed to parse: wrong CRC, unknown id, truncated, garbage."""
    dropped_frames: int = 0
    """Datagrams with more than ``MAX_FRAMES`` frames: those beyond it were dropped unparsed."""
    datagrams_in: int = 0
    datagrams_out: int = 0
    clamped: int = 0
    """Fields of sent messages that were out of their MAVLink type's range (clamped)."""
    send_errors: int = 0
    """Datagrams the kernel refused (nobody bound at the target yet, or no buffer space)."""
    refused_datagrams: int = 0
    """Exclusive links: datagrams from an address other than the target, dropped unread."""
    refused_frames: int = 0
    """Exclusive links: frames (from the target's address) of a system other than the expected
    one; signing links: frames unsigned, forged or replayed (``vehicles.mavlink.signing``)."""


def unsent(sock: socket.socket) -> int:
    """What of the bytes written to ``sock`` has not reached the other end yet (Linux's SIOCOUTQ,
    TIOCOUTQ's number): for TCP the bytes the peer's kernel has not acknowledged, so 0 means that
    everything written is in the peer's socket, whenever the peer reads it; for UDP the datagrams
    still in this host's send path. 0 where the call is refused (a closed socket)."""
    try:
        return int.from_bytes(fcntl.ioctl(sock.fileno(), termios.TIOCOUTQ, b"\0\0\0\0"), "little", signed=True)
    except (OSError, ValueError):
        return 0


_NETLINK_SOCK_DIAG, _SOCK_DIAG_BY_FAMILY, _NLM_F_REQUEST, _NLMSG_ERROR = 4, 20, 1, 2
_INET_DIAG_NOCOOKIE = 0xFFFFFFFF


def peer_unsent(sock: socket.socket) -> int:
    """What the far end of the TCP connection ``sock`` has written toward it that has not reached
    ``sock`` yet: the write queue of the far end's socket (bytes it holds unacknowledged), asked of
    the kernel by its 4-tuple (Linux's sock_diag, as ``ss`` asks; any user may). 0 means that all
    the far end wrote so far is in ``sock``, read or not. 0 also where the kernel cannot say (not
    Linux, not IPv4 TCP, the connection gone): the caller then takes what has arrived."""
    try:
        local_host, local_port = sock.getsockname()[:2]
        remote_host, remote_port = sock.getpeername()[:2]
        far_end = (
            struct.pack("!HH", remote_port, local_port)
            + socket.inet_aton(remote_host)
            + bytes(12)
            + socket.inet_aton(local_host)
            + bytes(12)
            + struct.pack("=III", 0, _INET_DIAG_NOCOOKIE, _INET_DIAG_NOCOOKIE)
        )
        request = struct.pack("=BBBBI", socket.AF_INET, socket.IPPROTO_TCP, 0, 0, 0xFFFFFFFF) + far_end
        header = struct.pack("=IHHII", 16 + len(request), _SOCK_DIAG_BY_FAMILY, _NLM_F_REQUEST, 1, 0)
        with socket.socket(socket.AF_NETLINK, socket.SOCK_DGRAM, _NETLINK_SOCK_DIAG) as netlink:
            netlink.settimeout(1.0)
            netlink.send(header + request)
            answer = netlink.recv(4096)
        if len(answer) < 16 + 72 or struct.unpack_from("=H", answer, 4)[0] == _NLMSG_ERROR:
            return 0
        return int(struct.unpack_from("=I", answer, 16 + 4 + 48 + 8)[0])  # inet_diag_msg.idiag_wqueue
    except (OSError, ValueError, AttributeError, struct.error):
        return 0


class MavlinkLink:
    """Args:
    system_id, component_id: this end's ids.
    bind: local address to receive on.
    target: where to send when nobody has talked to us yet, and always; None: only to those
        that talked (``udpin://``: a ground station's end, which waits to be talked to).
    tap: called with ``(direction, bytes)`` for every datagram received ("in") and every
        frame sent ("out"), e.g. by a recorder; None for no tap.
    pack_bytes: frames are packed into datagrams up to this size; in lockstep, where one
        datagram is one tick, it is ``MAX_PAYLOAD`` (everything of a tick in one datagram).
    exclusive_system: only the target talks to this link, as this system id: datagrams from
        any other address are dropped before they are read (nor tapped, nor answered), frames
        of any other system are dropped, both counted in ``stats``; frames go to the target
        only. None: every address that talks is a peer.
    """

    def __init__(
        self,
        system_id: int,
        component_id: int,
        bind: Address,
        target: Address | None,
        tap: Callable[[str, bytes], None] | None = None,
        pack_bytes: int = PACK_BYTES,
        exclusive_system: int | None = None,
    ) -> None:
        if exclusive_system is not None and target is None:
            raise ValueError("an exclusive link needs its target")
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        self.target = target
        self.tap = tap
        self.pack_bytes = pack_bytes
        self.exclusive_system = exclusive_system
        self.stats = LinkStats()
        self._peers: OrderedDict[Address, None] = OrderedDict()
        self._pending = bytearray()
        self._rejected = 0
        """The codec's count of frames refused by signing, as of the last datagram."""
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(bind)
        self._sock.setblocking(False)

    @property
    def socket(self) -> socket.socket:
        return self._sock

    @property
    def address(self) -> Address:
        return self._sock.getsockname()

    def in_flight(self) -> int:
        """Bytes sent that the kernel still holds on their way (``unsent``)."""
        return unsent(self._sock)

    def peer_in_flight(self) -> int:
        """0: a datagram the far end sent is here whole or not at all (nothing to wait for)."""
        return 0

    def close(self) -> None:
        self.flush()
        self._sock.close()

    def __enter__(self) -> MavlinkLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def send(self, msg: mavlink.MAVLink_message) -> None:
        """Encode ``msg`` with the next sequence number and queue it for the target and every
        peer; ``flush`` (or a full datagram) sends it."""
        self.send_frame(self.encode(msg))

    def encode(self, msg: mavlink.MAVLink_message) -> bytes:
        """``msg``'s frame with the next sequence number (a frame a faulty link may then lose)."""
        frame, clamped = pack(msg, self.mav)
        self.stats.clamped += clamped
        self.mav.seq = (self.mav.seq + 1) % 256
        return frame

    def send_frame(self, frame: bytes) -> None:
        """Queue an encoded frame (``encode``) as ``send`` does."""
        self.stats.sent += 1
        if self.tap:
            self.tap("out", frame)
        if len(self._pending) + len(frame) > self.pack_bytes:
            self.flush()
        self._pending += frame

    def flush(self, always: bool = False) -> None:
        """Send the queued frames as one datagram to the target and every peer; with ``always``
        an empty one too (in lockstep a datagram is a tick, even with nothing in it)."""
        if not self._pending and not always:
            return
        data, self._pending = bytes(self._pending), bytearray()
        for addr in (*((self.target,) if self.target is not None else ()), *self._peers):
            try:
                self._sock.sendto(data, addr)
                self.stats.datagrams_out += 1
            except OSError:
                self.stats.send_errors += 1  # nobody listening there (yet): UDP does not care

    def receive(self, handle: Callable[[mavlink.MAVLink_message], None], budget: int = 500) -> int:
        """Parse up to ``budget`` waiting datagrams, for at most ``RECEIVE_BUDGET_S``, and hand
        each good message to ``handle``; returns how many were delivered (refused ones count
        against the budget, not here). The wall clock's loop only: lockstep takes one datagram
        a tick with ``receive_one``, whose work is bounded by frames, never by time."""
        count = delivered = 0
        deadline = time.monotonic() + RECEIVE_BUDGET_S
        while count < budget and time.monotonic() < deadline:
            try:
                data, addr = self._sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:
                continue  # ICMP port unreachable from an earlier send to a closed port
            count += 1
            delivered += self._deliver(data, addr, handle)
        return delivered

    def receive_one(self, handle: Callable[[mavlink.MAVLink_message], None], timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` for one datagram and hand its messages to ``handle``; False
        when none came or it was refused."""
        ready, _, _ = select.select([self._sock], [], [], timeout_s)
        if not ready:
            return False
        try:
            data, addr = self._sock.recvfrom(MAX_DATAGRAM)
        except (BlockingIOError, InterruptedError, ConnectionRefusedError):
            return False
        return self._deliver(data, addr, handle)

    def _deliver(self, data: bytes, addr: Address, handle: Callable[[mavlink.MAVLink_message], None]) -> bool:
        if self.exclusive_system is not None and addr != self.target:
            self.stats.refused_datagrams += 1
            return False
        self.stats.datagrams_in += 1
        self._note_peer(addr)
        if self.tap:
            self.tap("in", data)
        for msg in self._parse(data):
            handle(msg)
        return True

    def _reset_parser(self) -> None:
        """Forget any partial frame: over UDP a frame never spans two datagrams, so a truncated
        one must not swallow the start of the next datagram."""
        self.mav.buf = bytearray()
        self.mav.buf_index = 0
        self.mav.expected_length = mavlink.HEADER_LEN_V1 + 2
        self.mav.have_prefix_error = False

    def _parse(self, data: bytes) -> list[mavlink.MAVLink_message]:
        """The frames of one datagram, at most ``MAX_FRAMES``: a datagram of whole MAVLink 2
        frames (what every sender here sends) is cut at its frame lengths and each frame decoded
        (``_decode_frames``); anything else goes through pymavlink's byte-by-byte parser
        (``parse_buffer`` with a limit), which copes with garbage and MAVLink 1."""
        cut = v2_frames(data, MAX_FRAMES)
        try:
            msgs = self._decode_frames(data, *cut) if cut is not None else self._parse_bytes(data)
        except Exception:  # noqa: BLE001 - pymavlink raises bare Exception subclasses on garbage
            self.stats.bad += 1
            return []
        return self._sort(msgs)

    def _decode_frames(self, data: bytes, frames: list[bytearray], more: bool) -> list[mavlink.MAVLink_message]:
        """What pymavlink's parser makes of ``data``, cut into ``frames`` already (``more``: bytes
        beyond them, dropped): each decoded as pymavlink decodes it (``vehicles.mavlink.codec``: CRC,
        signature), a frame that fails as BAD_DATA, the codec's counters kept as it keeps them."""
        mav = self.mav
        mav.total_bytes_received += len(data)
        msgs: list[mavlink.MAVLink_message] = []
        for frame in frames:
            try:
                m = codec.decode(mav, frame)
            except mavlink.MAVError as reason:
                m = mavlink.MAVLink_bad_data(frame, reason.message)
                mav.total_receive_errors += 1
            mav.total_packets_received += 1
            msgs.append(m)
        self.stats.dropped_frames += more
        return msgs

    def _parse_bytes(self, data: bytes) -> list[mavlink.MAVLink_message]:
        """pymavlink's byte-by-byte parser over ``data`` (it raises on some garbage)."""
        self._reset_parser()
        msgs: list[mavlink.MAVLink_message] = []
        m = self.mav.parse_char(data)
        while m is not None:
            msgs.append(m)
            if len(msgs) == MAX_FRAMES:
                self.stats.dropped_frames += self.mav.buf_len() > 0
                break
            m = self.mav.parse_char(b"")
        return msgs

    def _sort(self, msgs: list[mavlink.MAVLink_message]) -> list[mavlink.MAVLink_message]:
        """The good messages of a datagram; the bad, unsigned and foreign ones counted."""
        good = []
        refused, self._rejected = self.mav.signing.reject_count - self._rejected, self.mav.signing.reject_count
        self.stats.refused_frames += refused  # unsigned, forged or replayed (vehicles.signing)
        self.stats.bad -= refused  # each of those also came out as BAD_DATA
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                self.stats.bad += 1
            elif self.exclusive_system is not None and m.get_srcSystem() != self.exclusive_system:
                self.stats.refused_frames += 1
            else:
                self.stats.received += 1
                good.append(m)
        return good

    def _note_peer(self, addr: Address) -> None:
        if addr == self.target or self.exclusive_system is not None:
            return
        self._peers[addr] = None
        self._peers.move_to_end(addr)
        while len(self._peers) > MAX_PEERS:
            self._peers.popitem(last=False)
