"""swarm replay FILE: the recording on Zenoh again, waiting for subscribers, filtered, paused,
stepped, looped; and the playback clock."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import pytest

from contracts import bus
from harness.recording.playback import PlaybackClock, terminal_commands
from harness.recording.reader import Recording
from harness.run.ports import free_port

GOLDEN = Path(__file__).resolve().parent.parent / "recordings" / "pace2.mcap"
WAIT_S = 30.0


class Player:
    """``swarm replay`` in a child process on its own router port; always stopped."""

    def __init__(self, *args: str) -> None:
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "harness.cli", "replay", str(GOLDEN), "--listen", self.endpoint, *args],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )

    def __enter__(self) -> Player:
        assert self.proc.stderr is not None
        self.proc.stderr.readline()  # "swarm replay: FILE, listening on ...": subscribers may come
        return self

    def __exit__(self, *exc: object) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.communicate()

    def finish(self) -> tuple[int, str]:
        out, err = self.proc.communicate(timeout=WAIT_S)
        return self.proc.returncode, out + err


def receive(
    endpoint: str,
    key: str,
    until: Callable[[list[bus.Received]], bool],
    control: str | None = None,
    commands: tuple[str, ...] = (),
) -> list[bus.Received]:
    """Subscribe (retrying until the player's router is up), then take samples until ``until(got)``."""
    got: list[bus.Received] = []
    with bus.open_session(endpoint) as session:
        inbox = bus.Inbox(session, key)
        sender = bus.Publisher(session, control) if control else None
        for command in commands:
            assert sender is not None, "commands need a control key"
            sender.put(0, command.encode())
            got.append(inbox.get(WAIT_S))
        while not until(got):
            got.append(inbox.get(WAIT_S))
        if sender is not None:
            sender.put(0, b"quit")
    return got


def recorded(topics: list[str] | None = None) -> list[tuple[str, int, bytes]]:
    with Recording(GOLDEN) as rec:
        return [(m.topic, m.log_time_ns, m.data) for m in rec.messages(topics, time_order=True)]


def test_every_message_arrives_in_order_with_its_stamp_when_the_subscriber_comes_late() -> None:
    expected = [m for m in recorded() if m[0].startswith("swarm/")]
    with Player("--rate", "20") as player:
        got = receive(player.endpoint, "swarm/pace2/**", lambda g: len(g) >= len(expected))
        code, output = player.finish()
    assert code == 0, output
    assert [(r.key, r.time_ns, r.payload) for r in got] == expected
    assert f"published {len(recorded())} messages" in output  # the Foxglove topics too


def test_topics_start_and_run_id_select_and_rename() -> None:
    expected = [m for m in recorded(["swarm/pace2/agent/0/state", "swarm/pace2/clock"]) if m[1] >= 5_000_000_000]
    with Player("--rate", "20", "--topics", "agent/0/st*", "swarm/pace2/clock", "--start", "5", "--run", "again") as p:
        got = receive(p.endpoint, "swarm/again/**", lambda g: len(g) >= len(expected))
        code, output = p.finish()
    assert code == 0, output
    assert Counter(r.key for r in got) == {
        "swarm/again/agent/0/state": len(expected) // 2,
        "swarm/again/clock": len(expected) // 2,
    }
    assert [r.time_ns for r in got] == [t for _, t, _ in expected]


def test_foxglove_topics_lose_their_leading_slash() -> None:
    count = sum(1 for m in recorded() if m[0] == "/foxglove/scene")
    with Player("--rate", "20", "--topics", "/foxglove/scene") as player:
        got = receive(player.endpoint, "foxglove/**", lambda g: len(g) >= count)
        assert player.finish()[0] == 0
    assert {r.key for r in got} == {"foxglove/scene"}


def test_paused_playback_publishes_one_message_per_step() -> None:
    first = recorded(["swarm/pace2/clock"])[:3]
    with Player("--paused", "--topics", "clock") as player:
        got = receive(
            player.endpoint,
            "swarm/pace2/clock",
            lambda g: True,
            control="swarm/pace2/replay/control",
            commands=("step", "step", "step"),
        )
        code, output = player.finish()
    assert code == 0, output
    assert [r.payload for r in got] == [m[2] for m in first]
    assert "published 3 messages" in output


def test_a_loop_plays_again_until_interrupted() -> None:
    (target,) = recorded(["swarm/pace2/targets"])[:1]
    with Player("--loop", "--rate", "50", "--topics", "targets") as player:
        got = receive(player.endpoint, "swarm/pace2/targets", lambda g: len(g) >= 3)
        player.proc.send_signal(signal.SIGINT)
        code, output = player.finish()
    assert code == 130, output
    assert all(r.payload == target[2] for r in got[:1])
    assert "loops done" in output


def test_the_playback_clock_runs_at_its_rate_stands_still_when_paused_and_jumps() -> None:
    wall = [100.0]
    clock = PlaybackClock(5_000_000_000, rate=2.0, paused=False, wall=lambda: wall[0])
    wall[0] += 1.5
    assert clock.now_ns() == 8_000_000_000
    assert clock.wall_until(9_000_000_000) == pytest.approx(0.5)
    clock.pause(True)
    wall[0] += 10.0
    assert clock.now_ns() == 8_000_000_000 and clock.wall_until(9_000_000_000) == float("inf")
    clock.jump(9_000_000_000)
    clock.pause(False)
    wall[0] += 0.25
    assert clock.now_ns() == 9_500_000_000


def test_a_player_can_join_an_existing_router_and_names_keys_nobody_heard() -> None:
    """--connect: the player is a client of the user's router; with --wait-for all and only the
    clock subscribed it starts after --wait and lists the keys that had no subscriber."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with bus.open_session(endpoint, router=True) as router:
        inbox = bus.Inbox(router, "swarm/pace2/clock")
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "harness.cli",
                "replay",
                str(GOLDEN),
                "--connect",
                endpoint,
                "--rate",
                "50",
                "--topics",
                "clock",
                "targets",
                "--wait-for",
                "all",
                "--wait",
                "1",
            ],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            first = inbox.get(WAIT_S)
            out, err = proc.communicate(timeout=WAIT_S)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
    assert proc.returncode == 0, err
    assert first.time_ns == 0 and "connected to" in err
    assert "no subscriber when playback began: swarm/pace2/targets" in err


def test_terminal_lines_become_commands() -> None:
    read, write = os.pipe()
    try:
        poll = terminal_commands(read)
        assert poll() == []
        os.write(write, b"p\n\ns\nresu")
        assert poll() == ["pause", "toggle", "step"]
        os.write(write, b"me\nq\n")
        assert poll() == ["resume", "quit"]
    finally:
        os.close(read)
        os.close(write)
