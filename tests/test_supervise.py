"""Process supervision: events, escalation, idempotent shutdown, no orphans."""

from __future__ import annotations

import select
import signal
import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from contracts.errors import ProcessError
from harness.run.supervise import ProcessEvent, ProcessSpec, Supervisor, group_members, stop_all

FAST = ((signal.SIGINT, 3.0), (signal.SIGTERM, 3.0), (signal.SIGKILL, 5.0))
"""Short graces, still long enough for a loaded machine to run a Python exit."""


IDLE = "import time\nwhile True:\n    time.sleep(0.1)\n"
"""A child's idle loop. Not one long sleep: a signal that lands just before the sleep's system
call is only acted on when the call returns (a CPython race), which would look like a hang."""

KERNEL_SIGINT = "import signal\nsignal.signal(signal.SIGINT, signal.SIG_DFL)\n"
"""A child's first line: SIGINT terminates it in the kernel, as it does a C program, instead of
raising KeyboardInterrupt. These tests are about the supervisor's escalation, and CPython
drops a KeyboardInterrupt raised while a finalizer runs: in CI, some runs had children that
outlived their SIGINT (-15 where -2 was due) in two or three of these tests."""


def python(name: str, code: str, log: Path | None = None) -> ProcessSpec:
    return ProcessSpec(name, (sys.executable, "-c", code), log)


class Rendezvous:
    """A UDP socket a child reports to once it is ready: the test waits on it, not on a sleep."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))

    def report(self, expression: str = "b'ready'") -> str:
        """Code for the child: send ``expression`` (bytes) here. The child closes its socket
        explicitly: an unclosed one is finalized with a ResourceWarning right after the send, and a
        SIGINT the test sends at that moment is raised inside the finalizer, where CPython drops it."""
        return (
            f"import socket\nwith socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:\n"
            f"    s.sendto({expression}, ('127.0.0.1', {self.sock.getsockname()[1]}))\n"
        )

    def wait(self, timeout_s: float = 10.0) -> bytes:
        readable, _, _ = select.select([self.sock], [], [], timeout_s)
        assert readable, "the child never reported"
        return self.sock.recv(1024)

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def rendezvous() -> Iterator[Rendezvous]:

    r = Rendezvous()
    yield r
    r.close()


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return False
    return state != "Z"


def test_exits_are_events(rendezvous: Rendezvous) -> None:
    events: list[ProcessEvent] = []
    with Supervisor(events.append, FAST) as sup:
        sup.start(python("quits", "raise SystemExit(3)"))
        sup.start(python("stays", KERNEL_SIGINT + rendezvous.report() + IDLE))
        rendezvous.wait()  # up and sleeping
        exits = sup.wait(10.0)
        assert [(e.name, e.returncode) for e in exits] == [("quits", 3)]
        assert sup.running == ["stays"]
    assert [(e.name, e.kind) for e in events] == [
        ("quits", "started"),
        ("stays", "started"),
        ("quits", "exited"),
        ("stays", "exited"),
    ]
    assert events[-1].returncode == -signal.SIGINT


@pytest.mark.parametrize(
    "ignored, expected",
    [
        ((), -signal.SIGINT),
        ((signal.SIGINT,), -signal.SIGTERM),
        ((signal.SIGINT, signal.SIGTERM), -signal.SIGKILL),
    ],
)
def test_shutdown_escalates(rendezvous: Rendezvous, ignored: tuple, expected: int) -> None:
    code = (
        KERNEL_SIGINT
        + "import time\n"
        + "".join(f"signal.signal({int(s)}, signal.SIG_IGN)\n" for s in ignored)
        + rendezvous.report()
        + IDLE
    )
    sup = Supervisor(escalation=FAST)
    sup.start(python("stubborn", code))
    rendezvous.wait()
    exits = sup.shutdown()
    assert [(e.name, e.returncode) for e in exits] == [("stubborn", expected)]
    assert sup.shutdown() == []  # twice is fine
    with pytest.raises(ProcessError):
        sup.start(python("late", "pass"))


def test_grandchildren_do_not_outlive_shutdown(rendezvous: Rendezvous) -> None:
    code = (
        KERNEL_SIGINT + "import subprocess, sys, time\n"
        "g = subprocess.Popen([sys.executable, '-c', 'import signal, time; "
        "signal.signal(signal.SIGINT, signal.SIG_IGN); time.sleep(60)'])\n"
        + rendezvous.report("str(g.pid).encode()")
        + IDLE
    )
    with Supervisor(escalation=FAST) as sup:
        sup.start(python("parent", code))
        grandchild = int(rendezvous.wait())
        assert alive(grandchild)
    assert not alive(grandchild)  # shutdown returned only once it was gone
    assert sup.survivors == []


def test_stop_all_waits_for_a_grandchild_that_outlives_its_parent(rendezvous: Rendezvous) -> None:
    """The leader exits at SIGINT while its child ignores SIGINT and SIGTERM: the group's SIGKILL
    ends the child, and stop_all waits until it is gone, though it is not stop_all's child."""
    code = (
        KERNEL_SIGINT + "import subprocess, sys\n"
        "g = subprocess.Popen([sys.executable, '-c', 'import signal, time; "
        "signal.signal(signal.SIGINT, signal.SIG_IGN); signal.signal(signal.SIGTERM, signal.SIG_IGN); "
        "time.sleep(60)'])\n" + rendezvous.report("str(g.pid).encode()") + IDLE
    )
    proc = subprocess.Popen([sys.executable, "-c", code], start_new_session=True)
    try:
        grandchild = int(rendezvous.wait())
        assert group_members([proc.pid]) == sorted([proc.pid, grandchild])
        assert stop_all([proc], FAST) == []
        assert not alive(grandchild) and group_members([proc.pid]) == []
    finally:
        proc.kill()
        proc.wait()


def test_output_goes_to_the_log(tmp_path: Path) -> None:
    log = tmp_path / "child.log"
    with Supervisor(escalation=FAST) as sup:
        sup.start(python("talks", "import sys; print('hello'); print('oops', file=sys.stderr)", log))
        sup.wait(10.0)
    assert log.read_text().split() == ["hello", "oops"]


def test_a_missing_program_is_a_process_error() -> None:
    with Supervisor(escalation=FAST) as sup, pytest.raises(ProcessError, match="cannot start ghost"):
        sup.start(ProcessSpec("ghost", ("/nonexistent/program",)))
