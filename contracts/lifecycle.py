"""What a child process of a run does to live and die with its launcher."""

from __future__ import annotations

import ctypes
import os
import signal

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
