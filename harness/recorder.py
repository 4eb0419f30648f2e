"""The recorder process: every message under ``swarm/<run>/`` into one MCAP file.

``python -m harness.recorder --bus EP --run R --out FILE [--metadata JSON] [--attach NAME=PATH]``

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
run's end time. On stop the recorder takes what is still in flight until the bus has been quiet
for ``QUIET_S``, writes everything stamped up to the end time (later stamps, such as a vehicle's
truth of the tick after the end, are dropped so that every run ends alike), and exits. SIGINT or
SIGTERM (a harness that died): write what is buffered and finish. A SIGKILL loses at most the
open chunk.
"""

from __future__ import annotations

import json
import signal
import sys
import time
from collections import defaultdict, deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from contracts import bus
from contracts.argv import FLOAT, JSON, PATH, STR, SWITCH, ArgvConfig, option
from contracts.errors import ConfigError
from contracts.lifecycle import exit_with_parent
from contracts.messages import canonical_json, schema_for
from harness import foxglove
from harness.mcap_writer import McapWriter

POLL_S = 0.005
"""Pause when the bus had nothing: the recorder is off the critical path, batches are cheaper."""
LAG_TICKS = 3
QUIET_S = 0.2


class RunRecorder:
    """Args:
    recorder: the open MCAP file.
    keys: the run's key space.
    goal_radius_m: drawn around the targets in the scene.
    """

    def __init__(self, recorder: McapWriter, keys: bus.Keys, goal_radius_m: float) -> None:
        self.out = recorder
        self.keys = keys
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
        self.end_ns: int | None = None
        """Set by the harness's stop: the run is over."""
        for topic, (name, schema) in foxglove.SCHEMAS.items():
            recorder.channel(topic, name, schema)

    def take(self, received: bus.Received) -> None:
        if received.key == self.keys.recorder_control:
            self._control(json.loads(received.payload))
            return
        self._buffer.append((received.time_ns, received.key, received.payload))
        self.late += received.time_ns < self._horizon_ns
        if received.key == self.keys.clock:
            self._clocks.append(received.time_ns)
            if len(self._clocks) > LAG_TICKS:
                self.flush(before_ns=self._clocks[-1 - LAG_TICKS])

    def _control(self, command: dict) -> None:
        if command["kind"] == "metadata":
            self.out.metadata(command["name"], command["values"])
        elif command["kind"] == "stop":
            self.end_ns = command["end_ns"]

    def finish(self) -> None:
        """Write what is buffered (up to the end time, if the harness gave one) and the stats."""
        if self.end_ns is not None:
            kept = [m for m in self._buffer if m[0] <= self.end_ns]
            self.dropped = len(self._buffer) - len(kept)
            self._buffer = kept
        self.flush()
        self.out.metadata(
            "recorder", {"messages": str(self.written), "late": str(self.late), "after_end": str(self.dropped)}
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
            role, _, rest = relative.partition("/")
            index, _, stream = rest.partition("/")
            if role == "vehicle" and stream == "truth":
                by_time[t_ns][int(index)] = json.loads(data)
            elif role == "agent" and stream == "state":
                commands[t_ns][int(index)] = json.loads(data)["command"]
            elif relative == "targets":
                self._targets = dict(enumerate(json.loads(data)["targets"]))
        for t_ns in sorted(by_time):
            self._derive(t_ns, by_time[t_ns], commands.get(t_ns, {}))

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
        rec = RunRecorder(out, keys, config.goal_radius_m)
        inbox = bus.PolledInbox(session, keys.everything)  # one subscriber: each process's order is kept
        token = bus.declare_alive(session, keys, "recorder", 0)
        _record(rec, inbox, lambda: bool(stopping))
        rec.finish()
        token.undeclare()
    print(f"recorder: {rec.written} messages -> {config.out}", file=sys.stderr)
    return 0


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
