"""How long a ground station waits for a vehicle's parameters (issue 15): MAVProxy 1.8.75 against
a vehicle process that is already up, from "Detected vehicle" to "Received N parameters", for

- the ArduPilot persona by MAVFTP (``@PARAM/param.pck`` in one burst, MAVProxy's default);
- the same vehicle with MAVProxy's FTP turned off (``set param_ftp false``): PARAM_REQUEST_LIST;
- the same vehicle behind a relay that drops every FILE_TRANSFER_PROTOCOL frame: a vehicle that
  does not answer MAVFTP, as this emulator was before (the baseline, measured in the same run);
- the PX4 persona, where MAVProxy's FTP attempt is refused and it falls back to the list.

    python bench/bench_gcs.py [--runs 3]
"""

from __future__ import annotations

import argparse
import socket
import statistics
import tempfile
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from harness.ground.mavproxy import mavproxy, vehicle
from harness.run.ports import free_udp_port

CASES = {
    "ardupilot, MAVFTP": ("ardupilot", (), False),
    "ardupilot, list (FTP off)": ("ardupilot", ("--cmd=set param_ftp false",), False),
    "ardupilot, FTP unanswered": ("ardupilot", (), True),
    "px4, FTP refused, list": ("px4", (), False),
}


@contextmanager
def ftp_dropping_relay(vehicle_port: int, gcs_port: int) -> Iterator[int]:
    """A UDP relay between the vehicle (its target: the port yielded) and the ground station at
    ``gcs_port`` that forwards every frame but FILE_TRANSFER_PROTOCOL, both ways."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.2)
    stop = threading.Event()
    parsers = {"up": mavlink.MAVLink(None), "down": mavlink.MAVLink(None)}

    def forward() -> None:
        while not stop.is_set():
            try:
                data, (_, port) = sock.recvfrom(65536)
            except TimeoutError:
                continue
            way, to = ("down", gcs_port) if port == vehicle_port else ("up", vehicle_port)
            frames = [
                m.get_msgbuf()
                for m in parsers[way].parse_buffer(data) or []
                if m.get_type() not in ("FILE_TRANSFER_PROTOCOL", "BAD_DATA")
            ]
            if frames:
                sock.sendto(b"".join(frames), ("127.0.0.1", to))

    thread = threading.Thread(target=forward, daemon=True)
    thread.start()
    try:
        yield sock.getsockname()[1]
    finally:
        stop.set()
        thread.join()
        sock.close()


def one(persona: str, options: tuple[str, ...], drop_ftp: bool) -> float:
    gcs_port, vehicle_port = free_udp_port(), free_udp_port()
    with tempfile.TemporaryDirectory() as tmp:
        if drop_ftp:
            with ftp_dropping_relay(vehicle_port, gcs_port) as relay, vehicle(persona, vehicle_port, relay):
                return _time(gcs_port, Path(tmp), options)
        with vehicle(persona, vehicle_port, gcs_port):
            return _time(gcs_port, Path(tmp), options)


def _time(port: int, workdir: Path, options: tuple[str, ...]) -> float:
    with mavproxy(port, workdir, options) as mp:
        detected = mp.wait("Detected vehicle", 30)
        return mp.wait("Received", 60) - detected


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    args = parser.parse_args()
    medians = {}
    for name, case in CASES.items():
        times = [one(*case) for _ in range(args.runs)]
        medians[name] = statistics.median(times)
        print(f"{name:28s} median {medians[name]:5.2f} s  (runs: {', '.join(f'{t:.2f}' for t in times)})")
    baseline = medians["ardupilot, FTP unanswered"]
    for name in ("ardupilot, MAVFTP", "ardupilot, list (FTP off)", "px4, FTP refused, list"):
        print(f"{name}: {baseline / medians[name]:.1f}x faster than a vehicle that leaves MAVFTP unanswered")


if __name__ == "__main__":
    main()
