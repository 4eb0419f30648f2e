"""``swarm replay FILE``: a recording's messages published on Zenoh again, with their timing.

As ``ros2 bag play`` does: in the file's order, which the recorder makes log-time order (a rare
late message is published at once, where it was written), each message when its time has come
(``rate`` times faster), from ``start_s`` on, optionally in a loop; only the topics that match ``topics`` globs.
Each message carries its recorded simulated time as the bus stamp (``contracts.bus``), so a
subscriber of the live bus reads a replay the same way. MCAP topics map to Zenoh keys as they
came: ``swarm/<run>/...`` (optionally under another run id) and ``/foxglove/...`` without its
leading slash (Zenoh keys have none).

Before the first message the player waits until the replayed keys have subscribers (rosbag2's
lost-first-messages problem): any of them, all of them or none, for at most ``wait_s``. Control
commands, on ``swarm/<run>/replay/control`` or typed on the terminal: ``pause``, ``resume``,
``toggle``, ``step`` (publish the next message while paused), ``quit``. With ``clock_hz`` the
playback time is published on ``swarm/<run>/replay/clock`` (``{"t_ns": ...}``) at that rate.
"""

from __future__ import annotations

import fnmatch
import os
import select
import sys
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from contracts import bus
from contracts.errors import ConfigError
from contracts.messages import canonical_json
from contracts.units import NS
from harness.recording.reader import Recording

CONTROL_POLL_S = 0.02
"""How often the player looks at the control commands and the clock's period, at most."""
WAIT_MODES = ("any", "all", "none")
COMMANDS = ("pause", "resume", "toggle", "step", "quit")


@dataclass(frozen=True)
class PlaybackOptions:
    rate: float = 1.0
    """Playback speed: 2.0 plays twice as fast as recorded."""
    loop: bool = False
    topics: tuple[str, ...] = ()
    """Globs over the recorded topic names (full or relative to swarm/<run>/); empty: all."""
    start_s: float = 0.0
    """Skip the first seconds of the recording."""
    paused: bool = False
    """Start paused (``resume`` or ``step`` to go on)."""
    clock_hz: float = 0.0
    """Publish the playback time this often (0: never)."""
    wait_for: str = "any"
    """Wait for subscribers of any replayed key, of all of them, or not at all."""
    wait_s: float = 30.0
    run_id: str | None = None
    """Publish under swarm/<run_id>/ instead of the recorded run's prefix."""

    def __post_init__(self) -> None:
        if not self.rate > 0 or self.start_s < 0 or self.clock_hz < 0 or self.wait_s < 0:
            raise ConfigError("rate must be > 0; start, clock rate and wait must be >= 0")
        if self.wait_for not in WAIT_MODES:
            raise ConfigError(f"wait_for must be one of {', '.join(WAIT_MODES)}, got {self.wait_for!r}")


@dataclass
class PlaybackStats:
    published: Counter = field(default_factory=Counter)
    """Messages per key."""
    loops: int = 0
    waited_s: float = 0.0
    unmatched: list[str] = field(default_factory=list)
    """Keys that had no subscriber when playback started."""


class Player:
    """Plays one recording on a Zenoh session it is given.

    Args:
        recording: the open recording.
        session: where to publish (a router of its own, or a client of the user's router).
        options: what and how to play.
        commands: extra command sources (a terminal), polled with the bus's control key.
    """

    def __init__(
        self,
        recording: Recording,
        session: zenoh.Session,
        options: PlaybackOptions,
        commands: Callable[[], list[str]] | None = None,
    ) -> None:
        self.rec = recording
        self.options = options
        self.prefix = recording.run_prefix()
        self.out_prefix = f"swarm/{options.run_id}" if options.run_id else self.prefix
        self.topics = [t for t in recording.topics if self._wanted(t)]
        if not self.topics:
            raise ConfigError(f"no topic of {recording.path} matches {', '.join(options.topics)}")
        self.publishers = {t: bus.Publisher(session, self.key(t)) for t in self.topics}
        self._control = bus.Inbox(session, f"{self.out_prefix}/replay/control")
        self._clock = bus.Publisher(session, f"{self.out_prefix}/replay/clock") if options.clock_hz else None
        self._commands = commands
        self.clock = PlaybackClock(recording.start_ns, options.rate, options.paused)
        self.stopped = False
        self._steps = 0
        self.stats = PlaybackStats()

    def _wanted(self, topic: str) -> bool:
        relative = topic.removeprefix(self.prefix + "/")
        return not self.options.topics or any(
            fnmatch.fnmatchcase(topic, g) or fnmatch.fnmatchcase(relative, g) for g in self.options.topics
        )

    def key(self, topic: str) -> str:
        """The Zenoh key a recorded topic is published on."""
        if topic.startswith(self.prefix + "/"):
            return self.out_prefix + topic[len(self.prefix) :]
        return topic.strip("/")

    # ------------------------------------------------------------------ the loop
    def play(self, stopping: Callable[[], bool] = lambda: False) -> PlaybackStats:
        self._wait_for_subscribers(stopping)
        while not (self.stopped or stopping()):
            self._play_once(stopping)
            if not self.options.loop:
                break
            self.stats.loops += 1
        return self.stats

    def _play_once(self, stopping: Callable[[], bool]) -> None:
        first_ns = self.rec.start_ns + int(self.options.start_s * NS)
        self.clock = PlaybackClock(first_ns, self.options.rate, self.paused)
        next_clock = time.monotonic()
        next_poll = 0.0
        for m in self.rec.messages(self.topics, start_ns=first_ns):  # file order: the recorder's time order
            while True:  # until the message is due (or stepped to), handling commands meanwhile
                if (now := time.monotonic()) >= next_poll:  # not per message: at full speed it would cost most
                    next_poll = now + CONTROL_POLL_S
                    self._poll_commands()
                    if self.stopped or stopping():
                        return
                    next_clock = self._publish_clock(next_clock)
                if self.clock.paused and self._steps:
                    self._steps -= 1
                    self.clock.jump(m.log_time_ns)
                    break
                left_s = self.clock.wall_until(m.log_time_ns)
                if left_s <= 0:
                    break
                time.sleep(min(left_s, CONTROL_POLL_S))
            self.publishers[m.topic].put(m.log_time_ns, m.data)
            self.stats.published[self.key(m.topic)] += 1

    def _publish_clock(self, due: float) -> float:
        """The playback time, if its period has come; returns when it is due next."""
        now = time.monotonic()
        if self._clock is None or now < due:
            return due
        t_ns = self.clock.now_ns()
        self._clock.put(t_ns, canonical_json({"t_ns": t_ns}))
        return max(due + 1.0 / self.options.clock_hz, now)

    # ------------------------------------------------------------------ control
    def _poll_commands(self) -> None:
        commands = [r.payload.decode(errors="replace") for r in self._control.drain()]
        if self._commands is not None:
            commands += self._commands()
        for command in commands:
            self.command(command.strip().lower())

    @property
    def paused(self) -> bool:
        return self.clock.paused

    def command(self, command: str) -> None:
        if command in ("pause", "resume", "toggle"):
            self.clock.pause({"pause": True, "resume": False, "toggle": not self.clock.paused}[command])
        elif command == "step":
            self.clock.pause(True)
            self._steps += 1
        elif command == "quit":
            self.stopped = True
        elif command:
            print(f"replay: unknown command {command!r} (commands: {', '.join(COMMANDS)})", file=sys.stderr)

    def _wait_for_subscribers(self, stopping: Callable[[], bool]) -> None:
        mode, start = self.options.wait_for, time.monotonic()
        while mode != "none" and time.monotonic() - start < self.options.wait_s and not stopping():
            matched = [p.has_subscribers() for p in self.publishers.values()]
            if (mode == "any" and any(matched)) or (mode == "all" and all(matched)):
                break
            time.sleep(CONTROL_POLL_S)
        self.stats.waited_s = time.monotonic() - start
        self.stats.unmatched = [self.key(t) for t, p in self.publishers.items() if not p.has_subscribers()]


class PlaybackClock:
    """Playback time: recorded time that runs ``rate`` times as fast as the wall clock, stands
    still while paused, and jumps when stepped."""

    def __init__(self, start_ns: int, rate: float, paused: bool, wall: Callable[[], float] = time.monotonic) -> None:
        self.rate = rate
        self.paused = paused
        self._t_ns = start_ns
        self._read_wall = wall
        self._wall = wall()

    def now_ns(self) -> int:
        now = self._read_wall()
        if not self.paused:
            self._t_ns += int((now - self._wall) * self.rate * NS)
        self._wall = now
        return self._t_ns

    def wall_until(self, t_ns: int) -> float:
        """Wall seconds until playback time reaches ``t_ns`` (infinite while paused)."""
        left = t_ns - self.now_ns()
        return left / NS / self.rate if not self.paused or left <= 0 else float("inf")

    def pause(self, paused: bool) -> None:
        self.now_ns()
        self.paused = paused

    def jump(self, t_ns: int) -> None:
        self.now_ns()
        self._t_ns = t_ns


def terminal_commands(fd: int) -> Callable[[], list[str]]:
    """Commands typed as lines on a terminal (file descriptor ``fd``): ``p``, ``r``, ``s``, ``q``
    or the whole words; an empty line toggles. Read unbuffered, so that every line typed counts."""
    short = {"p": "pause", "r": "resume", "s": "step", "q": "quit", "": "toggle"}
    pending = bytearray()

    def poll() -> list[str]:
        while select.select([fd], [], [], 0)[0]:
            chunk = os.read(fd, 4096)
            if not chunk:
                break
            pending.extend(chunk)
        *lines, rest = bytes(pending).split(b"\n")
        pending[:] = rest
        words = (line.decode(errors="replace").strip().lower() for line in lines)
        return [short.get(word, word) for word in words]

    return poll


def play_file(
    path: Path,
    endpoint: str,
    router: bool,
    options: PlaybackOptions,
    stopping: Callable[[], bool],
    interactive: bool,
    ready: Callable[[], None] = lambda: None,
) -> PlaybackStats:
    """Open ``path`` and a session (a router listening on ``endpoint``, or a client of it); call
    ``ready`` once subscribers can connect; play."""
    with Recording(path) as rec, bus.open_session(endpoint, router=router) as session:
        player = Player(rec, session, options, terminal_commands(sys.stdin.fileno()) if interactive else None)
        ready()
        return player.play(stopping)
