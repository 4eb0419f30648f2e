"""What a child process of a run does to live and die with its launcher."""

from __future__ import annotations

import ctypes
import os
import signal
import sys
from typing import NoReturn

PR_SET_PDEATHSIG = 1


def exit_with_parent(sig: signal.Signals = signal.SIGTERM) -> None:
    """Have the kernel send this process ``sig`` when its parent dies (Linux prctl
    PR_SET_PDEATHSIG): a child of a harness that was killed outright does not outlive it. Called
    by the children themselves (``--exit-with-parent``), not between fork and exec: the harness
    has threads, and Python's ``preexec_fn`` is unsafe then."""
    parent = os.getppid()
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0) != 0:
        raise OSError(ctypes.get_errno(), "prctl(PR_SET_PDEATHSIG) failed")
    if os.getppid() != parent:  # it died before the request took effect
        os.kill(os.getpid(), sig)


def exit_now(code: int) -> NoReturn:
    """Exit with ``code`` without the interpreter's finalization: a vehicle or agent process has
    closed its links and its Zenoh session by then, and what finalization would still do (tear
    down numba's compiled code, torch, Zenoh's runtime) costs about 0.4 CPU s. With 100 processes
    stopping at once on 2 cores that is 20 s, past the harness's grace (``ESCALATION``): they were
    killed by SIGTERM instead, and their exit codes in the recording depended on the machine's load."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(code)
