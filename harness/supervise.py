"""Stopping child processes by escalation, as ROS 2 launch does: SIGINT, SIGTERM, SIGKILL."""

from __future__ import annotations

import os
import signal
import subprocess

ESCALATION = (signal.SIGINT, signal.SIGTERM, signal.SIGKILL)


def stop_process(proc: subprocess.Popen, timeout_s: float = 5.0) -> int:
    """Stop ``proc`` and its process group (started with ``start_new_session=True``).

    Each signal gets ``timeout_s`` to work before the next; safe to call twice. Returns the exit code.
    """
    for sig in ESCALATION:
        if proc.poll() is not None:
            break
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            break
        except PermissionError:
            proc.send_signal(sig)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            continue
    code = proc.wait()
    for stream in (proc.stdin, proc.stdout, proc.stderr):
        if stream:
            stream.close()
    return code
