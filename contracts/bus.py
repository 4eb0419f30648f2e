"""The Zenoh bus of one run: sessions, keys, stamped publishing and queue-backed inboxes.

Topology: the harness opens the run's only router (``mode: router`` on an explicit
``tcp/127.0.0.1:PORT``); every child opens a client session to it, except the agents of a
wall-clock run: they are peers, linked to each other directly once the router introduced them.
One session's messages reach one subscriber in the order they were put, across keys. Nothing
more is ordered: not the callbacks of two subscribers, not messages of different sessions, not
even causally (what a client published before an acknowledgement may reach a third party after
the router's answer to it).
The lockstep protocol therefore never relies on cross-session order: the harness builds each
agent's input itself. Multicast scouting is off: one run never hears another.

Every payload is stamped with its simulated time (nanoseconds, 8-byte little-endian Zenoh
attachment), so the recorder never parses a payload to learn its log time.

A process that serves a group of members puts each kind of its per-tick messages as one sample, a
bundle (``Bundler``): ``vehicle/0-24/truth`` holds the truths of vehicles 0 to 24, each with its
own key, stamp and sequence number, which the inboxes unpack (``received``), so that every
consumer sees the members' messages as if each had been put alone. One sample instead of 25 saves
a Zenoh put, a receive and a callback per member and subscriber: most of the bus's CPU at 100
vehicles and more (docs/benchmarks.md).

Zenoh callbacks only hand the sample to a ``queue.SimpleQueue``; all work happens on the
owner's loop (``Inbox.get``), as the Zenoh documentation requires. Subscriptions, publishers
and tokens live as long as their session (closing it undeclares them).
"""

from __future__ import annotations

import json
import queue
import struct
from dataclasses import dataclass
from typing import Any

import zenoh

from contracts.errors import HarnessError

STAMP = struct.Struct("<qQ")
"""A sample's attachment: its simulated time (ns) and its publisher's sequence number (0, 1, ...
per key), by which the recorder counts what it did not get."""
BUNDLE_MARK = b"bundle/1"
"""A bundle's attachment (not a ``STAMP``'s size): its payload is parts, each a ``PART`` head,
the member's key and its payload."""
PART = struct.Struct("<HIqQ")
"""A bundle part's head: the key's length, the payload's length, the stamp's time and sequence number."""


class BusTimeout(HarnessError):
    """Nothing arrived on an inbox in time."""


@dataclass(frozen=True)
class Keys:
    """The run's key space: ``swarm/<run>/<role>/<id>/<stream>``."""

    run: str

    @property
    def prefix(self) -> str:
        return f"swarm/{self.run}"

    @property
    def everything(self) -> str:
        return f"{self.prefix}/**"

    @property
    def clock(self) -> str:
        return f"{self.prefix}/clock"

    @property
    def event(self) -> str:
        return f"{self.prefix}/event"

    @property
    def targets(self) -> str:
        return f"{self.prefix}/targets"

    @property
    def recorder_control(self) -> str:
        """The harness's instructions to the recorder (metadata, stop); not recorded."""
        return f"{self.prefix}/recorder/control"

    @property
    def recorder_flushed(self) -> str:
        """The recorder's word of how far its file is on disk (``{"t_ns": ...}``); not recorded."""
        return f"{self.prefix}/recorder/flushed"

    @property
    def sent_reports(self) -> str:
        """Where each process reports, as it stops, how many messages it put on each key
        (``report_sent``); the recorder's to read, not recorded."""
        return f"{self.prefix}/sent/*"

    def sent(self, name: str) -> str:
        return f"{self.prefix}/sent/{name.replace('/', '-')}"

    def vehicle(self, index: int | str, stream: str) -> str:
        return f"{self.prefix}/vehicle/{index}/{stream}"

    def agent(self, index: int | str, stream: str) -> str:
        return f"{self.prefix}/agent/{index}/{stream}"

    def alive(self, role: str, index: int | str) -> str:
        """Liveliness token of a process (not a message: subscribers of ``everything`` do not see it)."""
        return f"{self.prefix}/alive/{role}/{index}"


def config(endpoint: str, router: bool, listen: str = "") -> zenoh.Config:
    """A session for the run's router (``router=True``, listening on ``endpoint``), a client of
    it, or (``listen`` given) a peer that listens there and connects to ``endpoint``: peers learn
    of each other through the router (gossip) and link up directly, so that they keep hearing
    each other when the router is gone."""
    conf = zenoh.Config()
    conf.insert_json5("mode", '"router"' if router else '"peer"' if listen else '"client"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints" if router else "connect/endpoints", json.dumps([endpoint]))
    if not router:
        conf.insert_json5("listen/endpoints", json.dumps([listen] if listen else []))
    return conf


def open_session(endpoint: str, router: bool = False, listen: str = "") -> zenoh.Session:
    """Open a session (use it as a context manager: ``with open_session(...) as s:``)."""
    try:
        return zenoh.open(config(endpoint, router, listen))
    except zenoh.ZError as exc:
        raise HarnessError(f"cannot open a Zenoh session on {endpoint}: {exc}") from None


def _drain(q: queue.SimpleQueue) -> list:
    out = []
    while True:
        try:
            out.append(q.get_nowait())
        except queue.Empty:
            return out


def stamp_of(sample: zenoh.Sample) -> tuple[int, int]:
    """The simulated time (ns) and sequence number a sample was stamped with; (-1, -1) when it
    carries no stamp (a stranger's sample)."""
    att = sample.attachment
    if att is None:
        return -1, -1
    raw = att.to_bytes()
    if len(raw) != STAMP.size:
        return -1, -1
    time_ns, seq = STAMP.unpack(raw)
    return time_ns, seq


PARTS_PER_SAMPLE = 16
"""A bundle is put once it holds this many parts (and at ``flush``): large enough to save most of
the per-sample cost, small enough that its consumer works on the first parts while the rest are
made. One sample for a group of 100 took a run of 200 vehicles from 1.07x to 0.73x: every stage
of a tick then waited for the whole of the one before it."""


class Bundler:
    """Puts the messages of a group's publishers (one per member, one stream) as samples on
    ``key``, ``<prefix>/<role>/<first>-<last>/<stream>``, ``PARTS_PER_SAMPLE`` at a time and the
    rest at each ``flush``: what consumers of ``<role>/*/<stream>`` receive and unpack
    (``received``)."""

    def __init__(self, session: zenoh.Session, key: str, parts_per_sample: int = PARTS_PER_SAMPLE) -> None:
        self.key = key
        self._pub = session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
        self._parts: list[bytes] = []
        self._limit = parts_per_sample

    def add(self, key: str, time_ns: int, seq: int, payload: bytes) -> None:
        self._parts.append(pack_part(key, time_ns, seq, payload))
        if len(self._parts) >= self._limit:
            self.flush()

    def flush(self) -> None:
        """Put what was added since the last flush (nothing if nothing was)."""
        if self._parts:
            self._pub.put(b"".join(self._parts), attachment=BUNDLE_MARK)
            self._parts.clear()


def pack_part(key: str, time_ns: int, seq: int, payload: bytes) -> bytes:
    """One part of a bundle: ``PART``, the key, the payload."""
    raw = key.encode()
    return b"".join((PART.pack(len(raw), len(payload), time_ns, seq), raw, payload))


def bundle_key(keys: Keys, role: str, ids: tuple[int, ...], stream: str) -> str:
    """The key of a bundle of the members ``ids`` (consecutive) of ``role``."""
    return f"{keys.prefix}/{role}/{ids[0]}-{ids[-1]}/{stream}"


class Publisher:
    """Publishes stamped payloads on one key, reliably: ``BLOCK`` congestion control, because
    Zenoh's default (drop when a queue is full) loses messages that lockstep waits for.
    Not ``express``: on this machine an express put costs about 4x the CPU and the tick
    round trip is slower (docs/benchmarks.md). With a ``bundle``, ``put`` adds to it instead
    (the bundle's ``flush`` puts it), stamped and counted the same."""

    def __init__(self, session: zenoh.Session, key: str, bundle: Bundler | None = None) -> None:
        self.key = key
        self.sent = 0
        """Messages put so far: the next one's sequence number."""
        self._bundle = bundle
        self._pub = (
            None
            if bundle is not None
            else session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
        )

    def put(self, time_ns: int, payload: bytes) -> None:
        if self._bundle is not None:
            self._bundle.add(self.key, time_ns, self.sent, payload)
        else:
            assert self._pub is not None
            self._pub.put(payload, attachment=STAMP.pack(time_ns, self.sent))
        self.sent += 1

    def has_subscribers(self) -> bool:
        """Whether some subscriber matches the key now (Zenoh's matching status)."""
        assert self._pub is not None, "a bundled publisher has no matching status of its own"
        return bool(self._pub.matching_status.matching)  # type: ignore[attr-defined]  # the stub says bool; it is a MatchingStatus


def report_sent(session: zenoh.Session, keys: Keys, name: str, publishers: list[Publisher]) -> None:
    """Tell the recorder how many messages ``publishers`` put, each on its key (a process's last
    words: the recorder then knows what never reached it, the tail included)."""
    counts = {p.key: p.sent for p in publishers}
    session.put(
        keys.sent(name), json.dumps(counts, sort_keys=True).encode(), congestion_control=zenoh.CongestionControl.BLOCK
    )


@dataclass(frozen=True)
class Received:
    key: str
    time_ns: int
    payload: bytes
    seq: int = -1
    """The publisher's sequence number on this key; -1 when the sample had no stamp."""

    @classmethod
    def of(cls, sample: zenoh.Sample) -> Received:
        time_ns, seq = stamp_of(sample)
        return cls(str(sample.key_expr), time_ns, sample.payload.to_bytes(), seq)


def received(sample: zenoh.Sample) -> list[Received]:
    """A sample as what was put: itself, or a bundle's parts (``Bundler``). A bundle that does
    not parse, or whose part names a key outside its span, comes as itself, unstamped: refused
    and counted downstream as any stranger's sample is."""
    att = sample.attachment
    if att is None or att.to_bytes() != BUNDLE_MARK:
        return [Received.of(sample)]
    key, payload = str(sample.key_expr), sample.payload.to_bytes()
    try:
        return unbundle(key, payload)
    except ValueError:
        return [Received(key, -1, payload)]


def unbundle(key: str, payload: bytes) -> list[Received]:
    """The parts of bundle ``key``'s ``payload``; ``ValueError`` if it does not parse or names a
    key that is not one of ``<prefix>/<role>/<i>/<stream>``, i in ``first``-``last`` of ``key``."""
    prefix, span, stream = _bundle_parts(key)
    first, last = (int(x) for x in span.split("-"))
    out, at, size = [], 0, len(payload)
    while at < size:
        if at + PART.size > size:
            raise ValueError(f"bundle {key}: a part's head is cut at byte {at}")
        key_len, data_len, time_ns, seq = PART.unpack_from(payload, at)
        start = at + PART.size
        at = start + key_len + data_len
        if at > size:
            raise ValueError(f"bundle {key}: a part runs past its end")
        part_key = payload[start : start + key_len].decode(errors="replace")
        index = part_key.removeprefix(prefix).removesuffix(stream)
        if not (part_key.startswith(prefix) and part_key.endswith(stream) and index.isdigit()):
            raise ValueError(f"bundle {key}: a part of {part_key!r}")
        if not first <= int(index) <= last:
            raise ValueError(f"bundle {key}: a part of member {index}")
        out.append(Received(part_key, time_ns, payload[start + key_len : at], seq))
    return out


def _bundle_parts(key: str) -> tuple[str, str, str]:
    """``<prefix>/<role>/<first>-<last>/<stream>`` -> (``<prefix>/<role>/``, the span, ``/<stream>``)."""
    for role in ("/vehicle/", "/agent/"):
        head, found, tail = key.rpartition(role)
        span, slash, stream = tail.partition("/")
        first, dash, last = span.partition("-")
        if found and slash and dash and first.isdigit() and last.isdigit() and int(first) <= int(last):
            return head + role, span, "/" + stream
    raise ValueError(f"{key!r} is not a bundle's key")


class Inbox:
    """Samples on ``keys`` (wildcards allowed), queued by the callback, taken on the owner's loop.
    Samples of one key keep their order; with several keys, their interleaving is arbitrary."""

    def __init__(self, session: zenoh.Session, *keys: str) -> None:
        self.key = ", ".join(keys)
        self._queue: queue.SimpleQueue[Received] = queue.SimpleQueue()
        self._subs = [session.declare_subscriber(key, self._take) for key in keys]

    def _take(self, sample: zenoh.Sample) -> None:
        for r in received(sample):
            self._queue.put(r)

    def get(self, timeout_s: float | None = None) -> Received:
        """The next sample; ``BusTimeout`` after ``timeout_s`` seconds (None: wait forever)."""
        try:
            return self._queue.get(timeout=timeout_s)
        except queue.Empty:
            raise BusTimeout(f"nothing on {self.key} for {timeout_s} s") from None

    def drain(self) -> list[Received]:
        """Everything queued now, without waiting."""
        return _drain(self._queue)


class PolledInbox:
    """Samples on one key expression, queued by Zenoh itself (a FIFO channel: no Python callback,
    so no GIL hand-over per sample) and taken in batches by a consumer that polls. For consumers
    off the lockstep's critical path, such as the recorder, where batching beats latency."""

    def __init__(self, session: zenoh.Session, key: str, capacity: int = 1 << 16) -> None:
        self.key = key
        self._sub = session.declare_subscriber(key, zenoh.handlers.FifoChannel(capacity))

    def take_all(self) -> list[Received]:
        """Everything queued now, in arrival order, without waiting."""
        out = []
        while (sample := self._sub.try_recv()) is not None:
            out += received(sample)
        return out


class Presence:
    """Which processes of the run are alive, from their liveliness tokens."""

    def __init__(self, session: zenoh.Session, keys: Keys) -> None:
        self._queue: queue.SimpleQueue[tuple[str, bool]] = queue.SimpleQueue()
        self.alive: set[str] = set()
        put = self._queue.put
        self._sub = session.liveliness().declare_subscriber(
            f"{keys.prefix}/alive/**", lambda s: put((str(s.key_expr), s.kind == zenoh.SampleKind.PUT)), history=True
        )  # tokens declared before this subscriber count too
        self._prefix = f"{keys.prefix}/alive/"

    def update(self, timeout_s: float | None = None) -> bool:
        """Apply what changed; wait up to ``timeout_s`` for the first change. True if any."""
        try:
            changes = [self._queue.get(timeout=timeout_s), *_drain(self._queue)]
        except queue.Empty:
            return False
        for key, present in changes:
            name = key.removeprefix(self._prefix)
            (self.alive.add if present else self.alive.discard)(name)
        return True


def declare_alive(session: zenoh.Session, keys: Keys, role: str, index: int | str) -> Any:
    """Announce this process; declare it after its subscribers, so that being seen means being ready."""
    return session.liveliness().declare_token(keys.alive(role, index))
