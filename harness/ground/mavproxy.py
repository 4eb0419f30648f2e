"""MAVProxy driven as a user drives it: ``mavproxy.py`` in a subprocess beside a vehicle process,
commands typed on its stdin, each line of its output timed. For ``tests/test_mavproxy.py`` and
``bench/bench_gcs.py``; MAVProxy itself is in the test extra.
"""

from __future__ import annotations

import queue
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

from harness.run.ports import free_udp_port
from harness.run.supervise import stop_process
from vehicles.config import VehicleOptions

MODULES = "param,ftp,wp,mode,arm,misc,cmdlong"
"""MAVProxy's modules loaded (no map, console or other GUI)."""


class MavProxy:
    """mavproxy.py in a subprocess: commands go to its stdin, each line of its output is timed."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self.proc = proc
        self.lines: queue.Queue[tuple[float, str]] = queue.Queue()
        self.seen: list[tuple[float, str]] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put((time.monotonic(), line.rstrip()))

    def send(self, command: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def wait(self, text: str, timeout_s: float) -> float:
        """When a line containing ``text`` came (monotonic s); waits on the output, not a timer."""
        for at, line in self.seen:
            if text in line:
                return at
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f"MAVProxy never said {text!r}; it said:\n" + self.transcript())
            try:
                at, line = self.lines.get(timeout=left)
            except queue.Empty:
                continue
            self.seen.append((at, line))
            if text in line:
                return at

    def transcript(self) -> str:
        return "\n".join(line for _, line in self.seen)


@contextmanager
def vehicle(persona: str, bind_port: int, target_port: int) -> Iterator[subprocess.Popen]:
    """A vehicle process on 127.0.0.1, yielded once it serves (its start line), stopped after."""
    where = VehicleOptions(bind=("127.0.0.1", bind_port), target=("127.0.0.1", target_port), persona=persona)
    proc = subprocess.Popen(
        [sys.executable, "-m", "vehicles", *where.to_argv()],
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        assert proc.stderr is not None
        for line in proc.stderr:  # the line it prints once its link is up (a pipe: an event)
            if "persona, system id" in line:
                break
        else:
            raise AssertionError(f"the vehicle exited ({proc.wait()}) before it served")
        threading.Thread(target=proc.stderr.read, daemon=True).start()  # drain: never block it
        yield proc
    finally:
        stop_process(proc)


@contextmanager
def mavproxy(port: int, workdir: Path, options: Sequence[str] = ()) -> Iterator[MavProxy]:
    """``mavproxy.py --master=udpin:127.0.0.1:PORT`` run in ``workdir`` (where it writes its logs)
    with more ``options``; stopped after."""
    exe = shutil.which("mavproxy.py", path=str(Path(sys.executable).parent))
    assert exe, "mavproxy.py is not installed (it is in the test extra)"
    proc = subprocess.Popen(
        [exe, f"--master=udpin:127.0.0.1:{port}", "--nowait", f"--default-modules={MODULES}", *options],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        cwd=workdir,
        start_new_session=True,
    )
    try:
        yield MavProxy(proc)
    finally:
        stop_process(proc)


@contextmanager
def mavproxy_and_vehicle(persona: str, workdir: Path, options: Sequence[str] = ()) -> Iterator[MavProxy]:
    """A vehicle of ``persona`` on fresh ports, up, then MAVProxy at its target."""
    gcs_port, vehicle_port = free_udp_port(), free_udp_port()
    with vehicle(persona, vehicle_port, gcs_port), mavproxy(gcs_port, workdir, options) as mp:
        yield mp


__all__ = ["MODULES", "MavProxy", "mavproxy", "mavproxy_and_vehicle", "vehicle"]
