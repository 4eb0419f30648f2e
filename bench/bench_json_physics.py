"""The identified model as ArduPilot SITL's JSON physics: how fast it answers frames.

    python bench/bench_json_physics.py [--frames 20000]
    python bench/bench_json_physics.py --sitl /path/to/arducopter [--seconds 30] [--instances 1,3] [--rates 1200,400]

Without ``--sitl``: a fabricated firmware sends quad-X servo packets and waits for each answer,
as ``SIM_JSON`` does, first in the process (``JsonSession.handle``, no socket) and then over UDP
to a ``python -m vehicles --backend ardupilot-json`` process. The baseline, measured in the same
run on the same path, is a physics that answers every frame with one constant JSON line: the
ratio is what the model itself costs. frames/s divided by ArduCopter's default 1200 Hz frame rate
is the real-time factor the physics allows at most.

With ``--sitl``: ArduCopter itself, 1 and 3 instances side by side, each on its own physics
process, for ``--seconds`` of wall clock each; then the same number of instances of ArduCopter
on its built-in multicopter physics (``--model quad --speedup 1000``). Each prints the firmware's
own simulated time per wall second (the real-time factor, from SYSTEM_TIME's time_boot_ms). With
``--rates``, each at those SIM_RATE_HZ (physics frames per simulated second; 1200 by default in
SITL, ArduCopter's main loop runs at 400).
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import orjson

from harness.run.firmware import SERIAL0_BASE, free_instances
from vehicles.firmware_physics.ardupilot_json import PORT, JsonSession, parse_servo_packet, servo_packet
from vehicles.firmware_physics.servo_physics import ServoPhysics

RATE_HZ = 1200
PHYSICS = [sys.executable, "-m", "vehicles", "--backend", "ardupilot-json"]
HOVERISH = (1650, 1650, 1650, 1650) + (1000,) * 12
CONSTANT = (
    b"\n"
    + orjson.dumps(
        {
            "timestamp": 0.0,
            "imu": {"gyro": [0, 0, 0], "accel_body": [0, 0, -9.80665]},
            "position": [0, 0, 0],
            "velocity": [0, 0, 0],
            "attitude": [0, 0, 0],
        }
    )
    + b"\n"
)

CONSTANT_SERVER = """
import socket, sys
sys.path.insert(0, {root!r})
from harness.run.firmware import SERIAL0_BASE, free_instances
from vehicles.firmware_physics.ardupilot_json import parse_servo_packet
sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
sock.bind(("127.0.0.1", {port}))
print("ready", flush=True)
while True:
    data, sender = sock.recvfrom(4096)
    parse_servo_packet(data)
    sock.sendto({answer!r}, sender)
"""


def in_process(frames: int) -> tuple[float, float]:
    """(model, constant) frames/s of the handler alone."""
    session = JsonSession(ServoPhysics())
    packets = [servo_packet(RATE_HZ, n, HOVERISH) for n in range(frames)]
    t = time.perf_counter()
    for p in packets:
        session.handle(p)
    model = frames / (time.perf_counter() - t)
    t = time.perf_counter()
    for p in packets:
        parse_servo_packet(p)
        _ = CONSTANT
    return model, frames / (time.perf_counter() - t)


def over_udp(argv: list[str], frames: int, port: int, ready: str) -> float:
    """frames/s of a physics process at ``port``, one frame in flight at a time."""
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        stream = proc.stderr if "vehicles" in argv else proc.stdout
        assert stream is not None and ready in stream.readline()
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as firmware:
            firmware.settimeout(10)
            for n in range(200):  # warm-up
                firmware.sendto(servo_packet(RATE_HZ, n, HOVERISH), ("127.0.0.1", port))
                firmware.recvfrom(4096)
            t = time.perf_counter()
            for n in range(200, 200 + frames):
                firmware.sendto(servo_packet(RATE_HZ, n, HOVERISH), ("127.0.0.1", port))
                firmware.recvfrom(4096)
            return frames / (time.perf_counter() - t)
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def physics_only(frames: int) -> None:
    model, constant = in_process(frames)
    ratio = model / constant
    print(f"in process   model {model:9.0f} frames/s   constant {constant:9.0f} frames/s   ratio {ratio:.3f}")
    port = free_port()
    ours = over_udp([*PHYSICS, "--bind", f"127.0.0.1:{port}"], frames, port, "physics on udp")
    port = free_port()
    root = str(Path(__file__).resolve().parents[1])
    code = CONSTANT_SERVER.format(root=root, port=port, answer=CONSTANT)
    base = over_udp([sys.executable, "-c", code], frames, port, "ready")
    print(
        f"over UDP     model {ours:9.0f} frames/s   constant {base:9.0f} frames/s   ratio {ours / base:.3f}   "
        f"real-time factor at {RATE_HZ} Hz at most: model {ours / RATE_HZ:.1f}, constant {base / RATE_HZ:.1f}"
    )


def sim_seconds(ports: list[int], wall_s: float) -> float:
    """The slowest instance's simulated seconds per wall second over ``wall_s`` (the firmware's
    time_boot_ms, from every message that carries it)."""
    from pymavlink import mavutil

    links = [mavutil.mavlink_connection(f"tcp:127.0.0.1:{p}", source_system=250, retries=100) for p in ports]
    for link in links:
        link.wait_heartbeat(timeout=60)
        link.mav.request_data_stream_send(link.target_system, link.target_component, 0, 10, 1)
    boot = [0.0] * len(links)

    def pump(until: float) -> None:
        while time.monotonic() < until:
            for k, link in enumerate(links):
                while (msg := link.recv_match(blocking=False)) is not None:
                    if hasattr(msg, "time_boot_ms"):
                        boot[k] = max(boot[k], msg.time_boot_ms / 1000.0)
            time.sleep(0.005)

    pump(time.monotonic() + 2.0)  # the streams begin
    first, t0 = list(boot), time.monotonic()
    pump(t0 + wall_s)
    wall = time.monotonic() - t0
    for link in links:
        link.close()
    return min(b - a for a, b in zip(first, boot)) / wall


def sitl_run(binary: Path, instances: int, json_physics: bool, seconds: float, rate_hz: int) -> float:
    """Real-time factor of ``instances`` ArduCopter SITL side by side, ``rate_hz`` physics frames
    per simulated second (SIM_RATE_HZ)."""
    copter = binary.resolve().parents[3] / "Tools" / "autotest" / "default_params" / "copter.parm"
    procs: list[subprocess.Popen] = []
    numbers = free_instances(instances)
    with tempfile.TemporaryDirectory() as tmp:
        rate = Path(tmp) / "rate.parm"
        rate.write_text(f"SIM_RATE_HZ {rate_hz}\n")
        defaults = f"{copter},{rate}"
        try:
            for i in numbers:
                if json_physics:
                    procs.append(subprocess.Popen([*PHYSICS, "--instance", str(i)], stderr=subprocess.DEVNULL))
                model = ["--model", "JSON:127.0.0.1"] if json_physics else ["--model", "quad"]
                argv = [str(binary), *model, "--speedup", "1000", "-I", str(i), "--defaults", defaults]
                workdir = Path(tmp) / f"sitl{i}"  # each its own eeprom.bin
                workdir.mkdir()
                procs.append(subprocess.Popen(argv, cwd=workdir, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
            return sim_seconds([SERIAL0_BASE + 10 * i for i in numbers], seconds)
        finally:
            for p in procs:
                p.send_signal(signal.SIGTERM)
            for p in procs:
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20000)
    parser.add_argument("--sitl", type=Path, help="an arducopter binary: measure the firmware too")
    parser.add_argument("--seconds", type=float, default=30.0, help="wall clock per SITL measurement")
    parser.add_argument("--instances", default="1,3")
    parser.add_argument("--rates", default=str(RATE_HZ), help="SIM_RATE_HZ values, Hz (ArduCopter's loop runs at 400)")
    args = parser.parse_args()
    print(f"{os.cpu_count()} CPUs; JSON port of instance 0: {PORT}")
    physics_only(args.frames)
    if args.sitl is None:
        return
    for rate in (int(x) for x in args.rates.split(",")):
        for n in (int(x) for x in args.instances.split(",")):
            print(f"ArduCopter x{n}, SIM_RATE_HZ {rate} ...", flush=True)
            ours = sitl_run(args.sitl, n, True, args.seconds, rate)
            print(f"  on the identified model {ours:.2f}x real time", flush=True)
            builtin = sitl_run(args.sitl, n, False, args.seconds, rate)
            print(
                f"ArduCopter x{n}, SIM_RATE_HZ {rate}: on the identified model {ours:.2f}x real time, "
                f"on its built-in physics {builtin:.2f}x, ratio {ours / builtin:.3f}"
            )


if __name__ == "__main__":
    main()
