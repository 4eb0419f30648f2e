"""A vehicle's MAVLink over byte streams: a TCP server (as ArduPilot SITL serves ``tcp:5760``)
and a serial line (a telemetry radio, or a pseudo-terminal in tests).

Beside the UDP link (``vehicles.mavlink.link``), on the wall clock only. Every connected client hears
everything the vehicle sends; each stream has its own parser, which keeps a partial frame until
the rest of it arrives (a stream has no datagrams to delimit frames). A client that stops
reading is dropped rather than let it block the vehicle: writes never wait.
"""

from __future__ import annotations

import os
import select
import socket
import termios
import time
import tty
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from vehicles.mavlink.link import MAX_FRAMES, Address, pack, peer_unsent, unsent

MAX_CLIENTS = 8
CONNECT_TIMEOUT_S = 0.2
"""How long one connection attempt of a client's end may block its loop."""
RECONNECT_S = 1.0
"""A client's end without a connection tries again this often (SITL restarted, a radio back)."""
READ_BYTES = 4096
"""Read at most this much from one stream per ``receive``."""
BAUD_CONSTANTS = {
    rate: getattr(termios, f"B{rate}")
    for rate in (9600, 19200, 38400, 57600, 115200, 230400, 460800, 921600)
    if hasattr(termios, f"B{rate}")
}


@dataclass
class StreamStats:
    received: int = 0
    sent: int = 0
    bad: int = 0
    """Frames that failed to parse."""
    clients: int = 0
    """TCP clients accepted so far."""
    dropped_clients: int = 0
    """TCP clients dropped: closed, reset, or not reading (their buffer full)."""
    connects: int = 0
    """Connections a client's end made (more than one: it reconnected)."""


class _Stream:
    """One byte stream (a TCP connection or a serial line) with its own parser."""

    def __init__(self, tcp: socket.socket | None, fd: int, system_id: int, component_id: int) -> None:
        self.tcp = tcp
        """The connection, or None for the serial line (``fd``)."""
        self.fd = fd
        self.parser = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.parser.robust_parsing = True

    def write(self, data: bytes) -> int:
        return self.tcp.send(data) if self.tcp is not None else os.write(self.fd, data)

    def read(self) -> bytes:
        return self.tcp.recv(READ_BYTES) if self.tcp is not None else os.read(self.fd, READ_BYTES)

    def close(self) -> None:
        if self.tcp is not None:
            self.tcp.close()
        else:
            os.close(self.fd)

    def frames(self, data: bytes, stats: StreamStats) -> list[mavlink.MAVLink_message]:
        """The whole frames ``data`` completes (a partial one waits in the parser for the rest)."""
        out: list[mavlink.MAVLink_message] = []
        try:
            m = self.parser.parse_char(data)
            while m is not None and len(out) < MAX_FRAMES:
                out.append(m)
                m = self.parser.parse_char(b"")
        except Exception:  # noqa: BLE001 - pymavlink raises bare Exception subclasses on garbage
            stats.bad += 1
            return []
        good = [m for m in out if m.get_type() != "BAD_DATA"]
        stats.bad += len(out) - len(good)
        stats.received += len(good)
        return good


class StreamLink:
    """Args:
    system_id, component_id: this end's ids.
    tcp: serve a TCP server on this address (None: no TCP).
    serial: a serial device and its baud rate (None: no serial line).
    connect: connect to the TCP server at this address (a client's end, ``tcpout://``); while
        not connected (the server is not up yet, or went away) it tries again every RECONNECT_S.
    """

    def __init__(
        self,
        system_id: int,
        component_id: int,
        tcp: Address | None = None,
        serial: tuple[str, int] | None = None,
        connect: Address | None = None,
    ) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.ids = (system_id, component_id)
        self.stats = StreamStats()
        self._pending = bytearray()
        self._streams: list[_Stream] = []
        self._server: socket.socket | None = None
        if serial is not None:
            self._streams.append(_Stream(None, _open_serial(*serial), *self.ids))
        if tcp is not None:
            self._server = socket.create_server(tcp, backlog=MAX_CLIENTS)
            self._server.setblocking(False)
        self._connect = connect
        self.tap: Callable[[str, bytes], None] | None = None
        """Told the raw MAVLink as it goes: ``("in", frame)`` for each frame queued for the far end
        (what it receives), ``("out", bytes)`` for each chunk read from it (what it sends)."""
        self._client: _Stream | None = None
        self._next_connect = 0.0
        self._reconnect()

    @property
    def tcp_address(self) -> Address | None:
        return None if self._server is None else self._server.getsockname()[:2]

    def send(self, msg: mavlink.MAVLink_message) -> None:
        """Encode ``msg`` with this link's next sequence number and queue it for every stream."""
        frame, _ = pack(msg, self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        self.stats.sent += 1
        self._pending += frame
        if self.tap is not None:
            self.tap("in", frame)

    def flush(self) -> None:
        """Write the queued frames to every stream without waiting: a TCP client that cannot take
        them all is dropped; a serial line loses what does not fit (as a radio would)."""
        data, self._pending = bytes(self._pending), bytearray()
        if not data:
            return
        for stream in list(self._streams):
            try:
                written = stream.write(data)
            except (BlockingIOError, InterruptedError):
                written = 0
            except OSError:
                self._drop(stream)
                continue
            if written < len(data) and stream.tcp is not None:
                self._drop(stream)

    def in_flight(self) -> int:
        """Bytes written to the TCP streams that their far ends have not acknowledged yet
        (``link.unsent``): 0 once all of it is in the far ends' sockets."""
        return sum(unsent(s.tcp) for s in self._streams if s.tcp is not None)

    def peer_in_flight(self) -> int:
        """Bytes the far ends of the TCP streams have written that are not here yet
        (``link.peer_unsent``): 0 once all they wrote so far can be read here."""
        return sum(peer_unsent(s.tcp) for s in self._streams if s.tcp is not None)

    def receive(self, handle: Callable[[mavlink.MAVLink_message], None]) -> int:
        """Accept waiting TCP clients, read what each stream has, hand each good message to
        ``handle``; returns how many were delivered."""
        self._accept()
        self._reconnect()
        delivered = 0
        for stream in list(self._streams):
            try:
                data = stream.read()
            except (BlockingIOError, InterruptedError):
                continue
            except OSError:
                self._drop(stream)
                continue
            if not data and stream.tcp is not None:
                self._drop(stream)  # the client closed its end
                continue
            if self.tap is not None:
                self.tap("out", data)
            for msg in stream.frames(data, self.stats):
                handle(msg)
                delivered += 1
        return delivered

    def receive_one(self, handle: Callable[[mavlink.MAVLink_message], None], timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` for input on any stream, then ``receive``; whether any
        message was delivered."""
        self._reconnect()
        fds = [s.fd for s in self._streams] + ([self._server.fileno()] if self._server is not None else [])
        ready, _, _ = select.select(fds, [], [], timeout_s)
        return bool(ready) and self.receive(handle) > 0

    def _reconnect(self) -> None:
        """A client's end without a connection: one attempt, at most every RECONNECT_S."""
        if self._connect is None or self._client is not None or time.monotonic() < self._next_connect:
            return
        self._next_connect = time.monotonic() + RECONNECT_S
        try:
            conn = socket.create_connection(self._connect, timeout=CONNECT_TIMEOUT_S)
        except OSError:
            return
        conn.setblocking(False)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._client = _Stream(conn, conn.fileno(), *self.ids)
        self._streams.append(self._client)
        self.stats.connects += 1

    @property
    def connected(self) -> bool:
        """Whether any stream is open (a client's end is lost with its connection)."""
        return bool(self._streams)

    def close(self) -> None:
        self.flush()
        for stream in self._streams:
            stream.close()
        self._streams.clear()
        if self._server is not None:
            self._server.close()

    def _accept(self) -> None:
        while self._server is not None:
            try:
                conn, _ = self._server.accept()
            except (BlockingIOError, InterruptedError):
                return
            if sum(s.tcp is not None for s in self._streams) >= MAX_CLIENTS:
                conn.close()
                self.stats.dropped_clients += 1
                continue
            conn.setblocking(False)
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._streams.append(_Stream(conn, conn.fileno(), *self.ids))
            self.stats.clients += 1

    def _drop(self, stream: _Stream) -> None:
        stream.close()
        self._streams.remove(stream)
        self.stats.dropped_clients += 1
        if stream is self._client:
            self._client = None


def _open_serial(device: str, baud: int) -> int:
    """``device`` opened raw at ``baud``, non-blocking; ``ValueError`` if it is no terminal."""
    if baud not in BAUD_CONSTANTS:
        raise ValueError(f"serial {device}: {baud} baud is not supported here ({sorted(BAUD_CONSTANTS)})")
    fd = os.open(device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    try:
        tty.setraw(fd)
        attrs = termios.tcgetattr(fd)
        attrs[4] = attrs[5] = BAUD_CONSTANTS[baud]  # ispeed, ospeed
        termios.tcsetattr(fd, termios.TCSANOW, attrs)
    except termios.error as exc:
        os.close(fd)
        raise ValueError(f"serial {device}: not a terminal ({exc})") from None
    return fd
