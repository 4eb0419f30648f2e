"""The recorder process: every message under ``swarm/<run>/`` into one MCAP file.

``python -m harness.recording.recorder --bus EP --run R --out FILE [--metadata JSON] [--attach NAME=PATH]``

Messages are buffered and written in (log time, topic) order, ``LAG_TICKS`` clock ticks behind
the harness's clock. The harness starts tick k only when it holds every state and truth of tick
k-1, so only the path from a process to the recorder can delay a message past the clock, and
by far less than that lag: the file's message order is the same in every run. A message that
comes later still is written when it comes (readers order by log time) and counted as late in
the ``recorder`` metadata record. Foxglove's
transforms and scene are derived from the vehicles' truth and the agents' targets as each tick
is written.

The harness talks to the recorder on ``swarm/<run>/recorder/control`` (not recorded): metadata
records (the facts that differ between runs: pids, host, wall time) and, last, ``stop`` with the
run's end time and how many messages the harness put on each key.

Nothing lost goes unnoticed: every message carries its publisher's sequence number, so the
recorder counts the gaps on each key, and each process reports, as it stops, how many it put on
each (``swarm/<run>/sent/*``, not recorded), which reveals a lost tail. The ``recorder`` metadata
record holds, per key, what was sent, received, written and missing (``ChannelCount``);
``swarm info`` shows it.

On stop the recorder takes what is still in flight until the bus has been quiet for
``QUIET_S``, writes everything stamped up to the end time (later stamps, such as a vehicle's
truth of the tick after the end, are dropped so that every run ends alike), and exits. SIGINT or
SIGTERM (a harness that died): write what is buffered and finish.

Flush policy: the recorder ends the open chunk (and hands it to the kernel) whenever the
written messages reach a new ``FLUSH_NS`` of simulated time, and says so on
``swarm/<run>/recorder/flushed``; in lockstep the harness holds the clock while the file lags
more than ``harness.run.recorder_link.RecorderLink.lag_ns`` behind it, so a SIGKILL loses at most that much,
however loaded the machine (docs/faults.md). A
file it cannot write (a full disk) ends it with ``EXIT_CANNOT_WRITE``.
"""

from __future__ import annotations

import json
import signal
import sys
import time
from collections import Counter, defaultdict, deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from contracts import bus
from contracts.argv import FLOAT, INT, JSON, PATH, STR, SWITCH, ArgvConfig, option
from contracts.errors import ConfigError
from contracts.lifecycle import exit_with_parent
from contracts.messages import canonical_json, known_key, parse_json, schema_for
from harness.recording import foxglove
from harness.recording.writer import McapWriter

POLL_S = 0.005
"""Pause when the bus had nothing: the recorder is off the critical path, batches are cheaper."""
LAG_TICKS = 3
QUIET_S = 0.2
EXIT_CANNOT_WRITE = 74
"""EX_IOERR: the recording could not be written (the harness names it so)."""
FUTURE_NS = 10_000_000_000
"""A message stamped this far past the newest clock is a stranger's (nobody runs ahead of it)."""
LAYOUT_CACHE = 4096
"""Keys whose place in the run's layout the recorder remembers."""
FLUSH_NS = 500_000_000
"""The open chunk goes to the file at each new half second of simulated time written."""


@dataclass
class ChannelCount:
    """One key's messages: what its publisher sent and what the recorder got of them."""

    received: int = 0
    written: int = 0
    missing: int = 0
    """Sequence numbers skipped (lost on the way)."""
    next_seq: int = 0
    sent: int | None = None
    """The publisher's own count, when it reported one."""

    def take(self, seq: int) -> None:
        """A message numbered ``seq`` (never below ``next_seq``: the recorder refuses those)."""
        self.received += 1
        self.missing += seq - self.next_seq
        self.next_seq = seq + 1

    @property
    def lost(self) -> int:
        """Missing in the sequence, and the tail the publisher sent after the last one received."""
        tail = 0 if self.sent is None else max(0, self.sent - self.next_seq)
        return self.missing + tail

    def as_dict(self) -> dict:
        return {"sent": self.sent, "received": self.received, "written": self.written, "lost": self.lost}


class RunRecorder:
    """Args:
    recorder: the open MCAP file.
    keys: the run's key space.
    goal_radius_m: drawn around the targets in the scene.
    """

    def __init__(self, recorder: McapWriter, keys: bus.Keys, goal_radius_m: float, members: int | None = None) -> None:
        self.out = recorder
        self.keys = keys
        self.members = members
        """How many vehicles (and agents) the run has: keys of others are a stranger's; None: any."""
        self.on_flush: Callable[[int], None] | None = None
        """Called with the newest stamp on disk after each flush (the process tells the harness)."""
        self.goal_radius_m = goal_radius_m
        self._buffer: list[tuple[int, str, bytes]] = []
        self._clocks: deque[int] = deque(maxlen=LAG_TICKS + 1)
        self._targets: dict[int, list[float]] = {}
        self._scene_targets: dict[int, list[float]] | None = None
        self._known: set[str] = set()
        self._horizon_ns = -1
        """Everything stamped before this has been written."""
        self.written = 0
        self.late = 0
        self.dropped = 0
        self.counts: dict[str, ChannelCount] = defaultdict(ChannelCount)
        self.refused: Counter[str] = Counter()
        """Messages not recorded, by reason (``_refusal``)."""
        self._layout: dict[str, bool] = {}
        """Whether each key heard so far is of the run's layout (asked once a key: every
        message passes here)."""
        self._flushed_ns = 0
        self.end_ns: int | None = None
        """Set by the harness's stop: the run is over."""
        for topic, (name, schema) in foxglove.SCHEMAS.items():
            recorder.channel(topic, name, schema)

    def take(self, received: bus.Received) -> None:
        if received.key == self.keys.recorder_control:
            self._control(parse_json(received.payload))
            return
        if received.key == self.keys.recorder_flushed:
            return  # its own word to the harness
        if received.key.startswith(self.keys.sent("")):
            self._sent(parse_json(received.payload))
            return
        reason = self._refusal(received)
        if reason:
            self.refused[reason] += 1
            return
        self.counts[received.key].take(received.seq)
        self._buffer.append((received.time_ns, received.key, received.payload))
        self.late += received.time_ns < self._horizon_ns
        if received.key == self.keys.clock:
            self._clocks.append(received.time_ns)
            if len(self._clocks) > LAG_TICKS:
                self.flush(before_ns=self._clocks[-1 - LAG_TICKS])

    def _refusal(self, r: bus.Received) -> str:
        """Why a message is not recorded (a stranger's: unstamped, off the run's layout, or
        replaying a sequence number already seen on its key), or "" to record it."""
        if r.seq < 0 or r.time_ns < 0:
            return "unstamped"
        relative = r.key.removeprefix(self.keys.prefix + "/")
        layout = self._layout.get(r.key)
        if layout is None:
            layout = known_key(relative, self.members)
            if len(self._layout) < LAYOUT_CACHE:  # a stranger's distinct keys must not grow it
                self._layout[r.key] = layout
        if not layout:
            return "not a key of the run"
        if self._clocks and r.time_ns > self._clocks[-1] + FUTURE_NS:
            return "from the future"
        count = self.counts.get(r.key)
        if count is not None and r.seq < count.next_seq:
            return "replayed"
        if not relative.startswith("vehicle/") or not relative.endswith(("/in", "/out")):
            if r.payload[:1] != b"{" or r.payload[-1:] != b"}":
                return "not a JSON object"
        return ""

    def _control(self, command: dict) -> None:
        if command["kind"] == "metadata":
            self.out.metadata(command["name"], command["values"])
        elif command["kind"] == "stop":
            self.end_ns = command["end_ns"]
            self._sent(command.get("sent", {}))

    def _sent(self, counts: dict) -> None:
        """A publisher's report of how many messages it put on each key."""
        for key, sent in counts.items():
            if isinstance(key, str) and key.startswith(self.keys.prefix + "/") and isinstance(sent, int):
                self.counts[key].sent = sent

    def finish(self) -> None:
        """Write what is buffered (up to the end time, if the harness gave one) and the stats."""
        if self.end_ns is not None:
            kept = [m for m in self._buffer if m[0] <= self.end_ns]
            self.dropped = len(self._buffer) - len(kept)
            self._buffer = kept
        self.flush()
        prefix = self.keys.prefix + "/"
        channels = {k.removeprefix(prefix): c.as_dict() for k, c in sorted(self.counts.items()) if c.sent or c.received}
        self.out.metadata(
            "recorder",
            {
                "messages": str(self.written),
                "late": str(self.late),
                "after_end": str(self.dropped),
                "lost": str(sum(c.lost for c in self.counts.values())),
                "refused": json.dumps(dict(sorted(self.refused.items())), separators=(",", ":")),
                "channels": json.dumps(channels, sort_keys=True, separators=(",", ":")),
            },
        )

    def flush(self, before_ns: int | None = None) -> None:
        """Write buffered messages stamped before ``before_ns`` (all when None), in order."""
        if before_ns is None:
            ready, self._buffer = self._buffer, []
        else:
            self._horizon_ns = max(self._horizon_ns, before_ns)
            ready = [m for m in self._buffer if m[0] < before_ns]
            self._buffer = [m for m in self._buffer if m[0] >= before_ns]
        ready.sort(key=lambda m: (m[0], m[1]))
        by_time: dict[int, dict[int, dict]] = defaultdict(dict)
        commands: dict[int, dict[int, list[float]]] = defaultdict(dict)
        prefix = self.keys.prefix + "/"
        for t_ns, key, data in ready:
            relative = key.removeprefix(prefix)
            if key not in self._known:
                self._known.add(key)
                self.out.channel(key, *schema_for(relative))
            self.out.write(key, t_ns, data)
            self.written += 1
            self.counts[key].written += 1
            role, _, rest = relative.partition("/")
            index, _, stream = rest.partition("/")
            if role == "vehicle" and stream == "truth":
                by_time[t_ns][int(index)] = parse_json(data)
            elif role == "agent" and stream == "state":
                commands[t_ns][int(index)] = parse_json(data)["command"]
            elif relative == "targets":
                self._targets = dict(enumerate(parse_json(data)["targets"]))
        for t_ns in sorted(by_time):
            self._derive(t_ns, by_time[t_ns], commands.get(t_ns, {}))
        if ready and ready[-1][0] // FLUSH_NS > self._flushed_ns // FLUSH_NS:
            self._flushed_ns = ready[-1][0]
            self.out.flush()
            if self.on_flush is not None:
                self.on_flush(self._flushed_ns)

    def _derive(self, t_ns: int, truths: dict[int, dict], commands: dict[int, list[float]]) -> None:
        """Transforms and velocities every tick; the scene when the targets change and once a
        simulated second (entities live until replaced; the repeat lets a player that seeks find one)."""
        self.out.write(foxglove.TRANSFORMS_TOPIC, t_ns, canonical_json(foxglove.transforms(t_ns, truths)))
        self.out.write(foxglove.VELOCITY_TOPIC, t_ns, canonical_json(foxglove.velocities(t_ns, truths, commands)))
        if self._targets != self._scene_targets or t_ns % foxglove.NS == 0:
            self._scene_targets = dict(self._targets)
            scene = foxglove.scene(t_ns, sorted(truths), self._targets, self.goal_radius_m)
            self.out.write(foxglove.SCENE_TOPIC, t_ns, canonical_json(scene))


@dataclass(frozen=True)
class RecorderConfig(ArgvConfig):
    """The recorder process: a run's bus into one MCAP file."""

    PROG = "python -m harness.recorder"

    bus: str = option("--bus", "the run's Zenoh router endpoint", STR)
    run: str = option("--run", "the run's key prefix swarm/RUN/", STR)
    out: Path = option("--out", "the .mcap file to write", PATH)
    goal_radius_m: float = option("--goal-radius", "drawn around each target in the scene, m", FLOAT, default=2.0)
    members: int | None = option(
        "--members", "the run's vehicles (and agents): keys of others are not recorded", INT, default=None
    )
    metadata: dict[str, dict[str, str]] = option(
        "--metadata", 'JSON {"name": {"key": "value"}} written at the start', JSON, default_factory=dict
    )
    attach: tuple[str, ...] = option(
        "--attach", "NAME=PATH: a file to attach (repeatable)", STR, default=(), repeated=True
    )
    exit_with_parent: bool = option(
        "--exit-with-parent", "finish (SIGTERM) when the parent process dies", SWITCH, default=False
    )

    def __post_init__(self) -> None:
        if any("=" not in item for item in self.attach):
            raise ValueError("--attach takes NAME=PATH")
        if not all(
            isinstance(v, dict) and all(isinstance(x, str) for kv in v.items() for x in kv)
            for v in self.metadata.values()
        ):
            raise ValueError('--metadata takes {"name": {"key": "value"}} with string keys and values')


def main(argv: list[str] | None = None) -> int:
    try:
        config = RecorderConfig.from_args(sys.argv[1:] if argv is None else argv)
    except ConfigError as exc:
        print(f"recorder: {exc}", file=sys.stderr)
        return 2
    stopping = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stopping.append(True))
    if config.exit_with_parent:
        exit_with_parent()
    try:
        rec = _serve(config, lambda: bool(stopping))
    except OSError as exc:  # a full disk, a vanished directory: the run cannot be recorded
        print(f"recorder: cannot write {config.out}: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_CANNOT_WRITE
    print(f"recorder: {rec.written} messages -> {config.out}", file=sys.stderr)
    return 0


def _serve(config: RecorderConfig, stopping: Callable[[], bool]) -> RunRecorder:
    """Record the run until the harness's stop (or a signal); the recorder's stats."""
    keys = bus.Keys(config.run)
    with McapWriter(config.out) as out, bus.open_session(config.bus) as session:
        for name, values in config.metadata.items():
            out.metadata(name, values)
        for item in config.attach:
            name, _, path = item.partition("=")
            out.attach(
                name,
                "application/octet-stream" if not name.endswith(".toml") else "application/toml",
                Path(path).read_bytes(),
            )
        rec = RunRecorder(out, keys, config.goal_radius_m, config.members)
        flushed = bus.Publisher(session, keys.recorder_flushed)
        rec.on_flush = lambda t_ns: flushed.put(t_ns, json.dumps({"t_ns": t_ns}).encode())
        inbox = bus.PolledInbox(session, keys.everything)  # one subscriber: each process's order is kept
        token = bus.declare_alive(session, keys, "recorder", 0)
        _record(rec, inbox, stopping)
        rec.finish()
        token.undeclare()
    return rec


def _record(rec: RunRecorder, inbox: bus.PolledInbox, stopping: Callable[[], bool]) -> None:
    """Take messages in batches until a signal, or until the harness's stop and then a quiet bus."""
    quiet_since = None
    while not stopping():
        batch = inbox.take_all()
        for received in batch:
            rec.take(received)
        if rec.end_ns is not None:
            now = time.monotonic()
            quiet_since = now if batch or quiet_since is None else quiet_since
            if now - quiet_since >= QUIET_S:
                return
        if not batch:
            time.sleep(POLL_S)
    for received in inbox.take_all():
        rec.take(received)


if __name__ == "__main__":
    sys.exit(main())
