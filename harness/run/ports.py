"""Free loopback ports for runs and tests (each run and test uses its own)."""

from __future__ import annotations

import contextlib
import socket


def free_ports(count: int, kind: int = socket.SOCK_STREAM) -> list[int]:
    """``count`` distinct loopback ports nobody holds now (TCP by default, ``socket.SOCK_DGRAM``
    for UDP). All are held until all are chosen: the kernel hands a just-closed port out again."""
    with contextlib.ExitStack() as stack:
        ports = []
        for _ in range(count):
            s = stack.enter_context(socket.socket(socket.AF_INET, kind))
            s.bind(("127.0.0.1", 0))
            ports.append(s.getsockname()[1])
        return ports


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    return free_ports(1, kind)[0]


def free_udp_port() -> int:
    return free_port(socket.SOCK_DGRAM)


def is_free(port: int, kind: int = socket.SOCK_STREAM) -> bool:
    """Whether nobody holds loopback ``port`` now (for fixed ports a program insists on: SITL's)."""
    with socket.socket(socket.AF_INET, kind) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True
