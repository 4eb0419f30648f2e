"""Child processes as ROS 2 launch runs them: each in its own process group, exits reported as
events, shutdown by escalation (SIGINT, then SIGTERM, then SIGKILL, each on a timer), safe to
call twice, and nothing left behind (a child's own children are killed with its group).

Waits are on the children's pidfds (Linux), so a supervisor sleeps until something exits.
"""

from __future__ import annotations

import os
import select
import signal
import subprocess
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Literal

from contracts.errors import ProcessError

Escalation = tuple[tuple[signal.Signals, float], ...]
ESCALATION: Escalation = ((signal.SIGINT, 5.0), (signal.SIGTERM, 3.0), (signal.SIGKILL, 5.0))
"""Signals sent in turn to what is still running, each followed by that many seconds of grace."""
REAP_S = 5.0
"""How long ``stop_all`` waits, after the last SIGKILL, for every member of the groups it killed
(grandchildren included, which the kernel, not we, reaps) to be gone."""


def _wait_exits(procs: Iterable[subprocess.Popen], timeout_s: float) -> None:
    """Return when every process in ``procs`` has exited or ``timeout_s`` has passed."""
    deadline = time.monotonic() + timeout_s
    pending = [p for p in procs if p.poll() is None]
    while pending and (left := deadline - time.monotonic()) > 0:
        _wait_any(pending, left)
        pending = [p for p in pending if p.poll() is None]


def _wait_any(procs: list[subprocess.Popen], timeout_s: float) -> None:
    """Return when one of ``procs`` exits (its pidfd becomes readable) or after ``timeout_s``."""
    fds = []
    try:
        for p in procs:
            try:
                fds.append(os.pidfd_open(p.pid))
            except ProcessLookupError:
                return  # already gone: the caller's poll() will see it
        select.select(fds, [], [], timeout_s)
    finally:
        for fd in fds:
            os.close(fd)


def group_members(pgids: Iterable[int]) -> list[int]:
    """The pids in the process groups ``pgids`` that have not exited (one scan of
    ``/proc/<pid>/stat``; zombies, which have exited and wait to be reaped, are not counted)."""
    wanted = set(pgids)
    members = []
    for entry in os.scandir("/proc"):
        if not entry.name.isdigit():
            continue
        try:
            stat = Path(entry.path, "stat").read_text()
        except OSError:
            continue  # gone since the scan began
        state, _ppid, group = stat[stat.rindex(")") + 2 :].split()[:3]
        if int(group) in wanted and state != "Z":
            members.append(int(entry.name))
    return members


def _wait_gone(pids: Iterable[int], timeout_s: float) -> list[int]:
    """Wait until every pid has exited (pidfds: works for processes that are not our children),
    at most ``timeout_s``; returns those still running."""
    fds: dict[int, int] = {}
    for pid in pids:
        try:
            fds[os.pidfd_open(pid)] = pid
        except ProcessLookupError:
            pass
    deadline = time.monotonic() + timeout_s
    try:
        while fds and (left := deadline - time.monotonic()) > 0:
            readable, _, _ = select.select(list(fds), [], [], left)
            for fd in readable:
                del fds[fd]
                os.close(fd)
        return sorted(fds.values())
    finally:
        for fd in fds:
            os.close(fd)


def _signal_group(proc: subprocess.Popen, sig: signal.Signals) -> None:
    try:
        os.killpg(proc.pid, sig)
    except ProcessLookupError:
        pass
    except PermissionError:
        proc.send_signal(sig)


def stop_all(procs: list[subprocess.Popen], escalation: Escalation = ESCALATION, reap_s: float = REAP_S) -> list[int]:
    """Stop every process (started with ``start_new_session=True``) and its group, concurrently:
    each signal goes to all that still run, then they get its grace period together. Then every
    group gets a SIGKILL for what its leader left behind, and ``stop_all`` returns only when all
    of them are gone, grandchildren included, or after ``reap_s``: the pids still running then
    (empty when everything stopped)."""
    for sig, grace_s in escalation:
        running = [p for p in procs if p.poll() is None]
        if not running:
            break
        for p in running:
            _signal_group(p, sig)
        _wait_exits(running, grace_s)
    left_behind = group_members(p.pid for p in procs)
    for p in procs:
        _signal_group(p, signal.SIGKILL)
        if p.poll() is None:
            p.wait()
    return _wait_gone(left_behind, reap_s)


def stop_process(proc: subprocess.Popen, timeout_s: float = 5.0) -> int:
    """Stop one process by escalation, ``timeout_s`` of grace per signal; returns its exit code."""
    survivors = stop_all([proc], tuple((sig, timeout_s) for sig, _ in ESCALATION))
    if survivors:
        raise ProcessError(f"processes {survivors} of pid {proc.pid}'s group survived SIGKILL")
    for stream in (proc.stdin, proc.stdout, proc.stderr):
        if stream:
            stream.close()
    return proc.returncode


@dataclass(frozen=True)
class ProcessSpec:
    """A child to start. Its stdout and stderr go to ``log_path`` (appended), or nowhere."""

    name: str
    argv: tuple[str, ...]
    log_path: Path | None = None
    cwd: Path | None = None
    """Its working directory (None: the harness's); made if missing."""
    env: tuple[tuple[str, str], ...] = ()
    """Variables set in its environment, beside the harness's own (firmware reads its setup there)."""


@dataclass(frozen=True)
class ProcessEvent:
    """A child started or exited (``returncode``: negative for the signal that ended it)."""

    name: str
    kind: Literal["started", "exited"]
    pid: int
    returncode: int | None = None


@dataclass
class _Child:
    spec: ProcessSpec
    proc: subprocess.Popen
    log: IO[bytes] | None
    reported: bool = False


class Supervisor:
    """Starts and watches children; ``shutdown`` (or leaving the ``with`` block) stops them.

    Args:
        on_event: called with every ``ProcessEvent``, in order.
        escalation: signals and grace periods of the shutdown.
    """

    def __init__(
        self, on_event: Callable[[ProcessEvent], None] | None = None, escalation: Escalation = ESCALATION
    ) -> None:
        self._on_event = on_event
        self._escalation = escalation
        self._children: list[_Child] = []
        self._closed = False
        self.survivors: list[int] = []
        """Pids of the children's groups still running after the shutdown's last SIGKILL and
        ``REAP_S`` (a process stuck in the kernel); empty after a clean shutdown."""

    def __enter__(self) -> Supervisor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.shutdown()

    def _emit(self, event: ProcessEvent) -> None:
        if self._on_event is not None:
            self._on_event(event)

    def start(self, spec: ProcessSpec) -> int:
        """Start ``spec`` in a new session (its own process group); returns its pid."""
        if self._closed:
            raise ProcessError(f"cannot start {spec.name}: the supervisor has shut down")
        if spec.cwd is not None:
            spec.cwd.mkdir(parents=True, exist_ok=True)
        log = open(spec.log_path, "ab") if spec.log_path else None  # noqa: SIM115 - closed at shutdown
        sink = log if log is not None else subprocess.DEVNULL
        try:
            proc = subprocess.Popen(
                spec.argv,
                stdin=subprocess.DEVNULL,
                stdout=sink,
                stderr=sink,
                start_new_session=True,
                cwd=spec.cwd,
                env={**os.environ, **dict(spec.env)} if spec.env else None,
            )
        except OSError as exc:
            if log:
                log.close()
            raise ProcessError(f"cannot start {spec.name}: {exc}") from exc
        self._children.append(_Child(spec, proc, log))
        self._emit(ProcessEvent(spec.name, "started", proc.pid))
        return proc.pid

    def pgid(self, name: str) -> int | None:
        """The process group of the running child ``name`` (its pid: each leads its own), or None."""
        for c in self._children:
            if c.spec.name == name and c.proc.poll() is None:
                return c.proc.pid
        return None

    def kill(self, name: str, timeout_s: float = 10.0) -> list[ProcessEvent]:
        """SIGKILL child ``name``'s group (a fault) and wait for its exit; returns the exits not
        reported before (its own among them, unless it was not running)."""
        pgid = self.pgid(name)
        if pgid is not None:
            child = next(c for c in self._children if c.proc.pid == pgid)
            _signal_group(child.proc, signal.SIGKILL)
            child.proc.wait(timeout_s)
        return self._collect()

    @property
    def running(self) -> list[str]:
        return [c.spec.name for c in self._children if c.proc.poll() is None]

    def wait(self, timeout_s: float) -> list[ProcessEvent]:
        """Block until a child exits (or ``timeout_s``); returns the exits not reported before."""
        live = [c.proc for c in self._children if c.proc.poll() is None]
        if live and not self._unreported():
            _wait_any(live, timeout_s)
        return self._collect()

    def poll(self) -> list[ProcessEvent]:
        """The exits not reported before, without waiting."""
        return self._collect()

    def _unreported(self) -> bool:
        return any(not c.reported and c.proc.poll() is not None for c in self._children)

    def _collect(self) -> list[ProcessEvent]:
        events = []
        for c in self._children:
            if not c.reported and c.proc.poll() is not None:
                c.reported = True
                events.append(ProcessEvent(c.spec.name, "exited", c.proc.pid, c.proc.returncode))
                self._emit(events[-1])
        return events

    def shutdown(self) -> list[ProcessEvent]:
        """Stop every child by escalation; safe to call twice. Returns the exits it caused."""
        self._closed = True
        self.survivors = stop_all([c.proc for c in self._children], self._escalation)
        events = self._collect()
        for c in self._children:
            if c.log is not None and not c.log.closed:
                c.log.close()
        return events
