"""The harness's side of the recorder: how far the recording on disk lags the clock (lockstep
holds the clock on it), the run's facts and its end sent as control messages, and the recovery
of a recording whose recorder the timeline killed."""

from __future__ import annotations

import json
import os
import platform
import time
from collections.abc import Callable

import zenoh

from contracts import bus
from contracts.errors import ProcessError
from contracts.units import NS
from harness.recording.recorder import FLUSH_NS, LAG_TICKS
from harness.recording.writer import recover
from harness.run.launch import Plan

RECORDER_FINISH_S = 30.0
"""How long the recorder may take to write the rest after the stop before it is signalled."""
POLL_S = 0.2


class RecorderLink:
    """Control messages to the recorder and its reports of what is on disk."""

    def __init__(self, plan: Plan, session: zenoh.Session, period_ns: int) -> None:
        keys = bus.Keys(plan.run_id)
        self.plan = plan
        self.period_ns = period_ns
        self.control = bus.Publisher(session, keys.recorder_control)
        self._flushed = bus.Inbox(session, keys.recorder_flushed)
        self.flushed_ns = 0
        """The newest stamp the recorder has on disk."""
        self.recovered: dict | None = None
        """What was recovered of a recording whose recorder the timeline killed."""

    @property
    def lag_ns(self) -> int:
        """How far the recording on disk may lag the clock: the recorder's own lag (LAG_TICKS
        behind the clock, writing what is stamped before that, one tick in flight) and a flush
        interval: 1 s at 10 Hz."""
        return FLUSH_NS + (LAG_TICKS + 2) * self.period_ns

    def hold(self, t_ns: int, check: Callable[[], None], frozen: Callable[[], bool], log: str) -> None:
        """Lockstep: return once the recording on disk lags no more than ``lag_ns`` behind
        ``t_ns`` (a recorder falls behind on a loaded machine, or the timeline froze it), so
        that a killed recorder never loses more than that (docs/faults.md). ``check`` looks at
        the children at every quiet poll; a scripted freeze's wait is no one's lateness."""
        waited = 0.0
        while True:
            for r in self._flushed.drain():
                self.flushed_ns = max(self.flushed_ns, r.time_ns)
            if t_ns - self.flushed_ns <= self.lag_ns:
                return
            try:
                self.flushed_ns = max(self.flushed_ns, self._flushed.get(POLL_S).time_ns)
            except bus.BusTimeout:
                check()
                waited += 0.0 if frozen() else POLL_S
                if waited > self.plan.tick_timeout_s:
                    raise ProcessError(
                        f"the recorder has written nothing after t={self.flushed_ns / NS:.1f} s for "
                        f"{waited:.1f} s (log: {log})"
                    ) from None

    def send(self, t_ns: int, command: dict) -> None:
        self.control.put(t_ns, json.dumps(command).encode())

    def publish_facts(self, t_ns: int, summary: dict, wall_s: float, pids: dict[str, int]) -> None:
        """Run-to-run facts into the recording's metadata (not messages)."""
        values = {
            "host": platform.node(),
            "harness_pid": str(os.getpid()),
            "pids": json.dumps(pids),
            "wall_s": repr(wall_s),
            "real_time_factor": repr(summary["real_time_factor"]),
            "finished_unix_ns": str(time.time_ns()),
        }
        self.send(t_ns, {"kind": "metadata", "name": "run_facts", "values": values})
        self.send(
            t_ns, {"kind": "metadata", "name": "summary", "values": {k: json.dumps(v) for k, v in summary.items()}}
        )

    def stop(self, t_ns: int, sent: dict[str, int]) -> None:
        """The end: the recorder writes what it has up to ``t_ns`` and checks it against what
        each harness publisher ``sent``."""
        self.send(t_ns, {"kind": "stop", "end_ns": t_ns, "sent": sent})

    def recover(self) -> str | None:
        """The timeline killed the recorder: keep its file as ``*.killed`` and write what a
        streaming read gets of it (every chunk written before the kill) as the recording. What
        was done, to say; None when the recorder had written no file."""
        out = self.plan.out
        if not out.exists():
            return None
        killed = out.with_name(out.name + ".killed")
        out.replace(killed)
        report = recover(killed, out)
        self.recovered = {"messages": report.messages, "complete": report.complete, "killed_file": str(killed)}
        return f"recorder killed: recovered {report.messages} messages into {out} (the original: {killed})"
