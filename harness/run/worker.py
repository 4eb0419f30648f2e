"""``swarm worker``: a host's share of runs that span machines (docs/hosts.md).

On each host of a hosts file, ``swarm worker --hosts FILE --name NAME`` runs a Zenoh router (its
host's address and port, connected to the harness's router, which it reaches whenever that is
up) and serves runs until stopped: for each, it starts the vehicle and agent processes the
harness sends it, supervises them as the harness supervises its own (their own process groups,
shutdown by escalation), and reports their starts and exits. The processes report their own
liveliness on the bus, as on one machine.

The harness and a worker talk on ``workers/<name>/...``, outside every run's keys (nothing of it
is recorded): ``start`` (a run's processes: names and command lines), ``stop``, and the worker's
``event`` (a process started or exited; ``stopped``: a run's processes are all gone). A worker
takes only command lines of ``python -m vehicles`` and ``python -m agents`` (run with its own
Python): the bus is no way to run anything else on a host. Who may reach its router at all is for
Zenoh's access control (docs/security.md).
"""

from __future__ import annotations

import json
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import zenoh

from contracts import bus
from contracts.errors import ConfigError, ProcessError
from harness.run.hosts import Host, Hosts, router_config
from harness.run.supervise import ProcessEvent, ProcessSpec, Supervisor

MODULES = ("vehicles", "agents")
"""What a worker starts: ``python -m`` of these only."""
START_TIMEOUT_S = 60.0
STOP_TIMEOUT_S = 30.0
POLL_S = 0.2


def keys_of(name: str) -> dict[str, str]:
    base = f"workers/{name}"
    return {"alive": f"{base}/alive", "start": f"{base}/start", "stop": f"{base}/stop", "event": f"{base}/event"}


def checked_spec(item: object, logs: Path) -> ProcessSpec:
    """A process the harness asked for, if it is one a worker starts (``MODULES``); run with this
    machine's Python. ``ConfigError`` otherwise."""
    if not isinstance(item, dict) or not isinstance(item.get("name"), str) or not isinstance(item.get("argv"), list):
        raise ConfigError("a process needs a name and an argv list")
    name, argv = item["name"], item["argv"]
    if not all(isinstance(a, str) for a in argv) or len(argv) < 3 or argv[1] != "-m" or argv[2] not in MODULES:
        raise ConfigError(f"{name}: a worker starts python -m {' or '.join(MODULES)} only")
    return ProcessSpec(name, (sys.executable, *argv[1:]), logs / (name.replace("/", "_") + ".log"))


@dataclass
class Worker:
    """One host's worker: ``serve`` until ``stopping``."""

    hosts: Hosts
    host: Host
    logs: Path
    _run: str = ""
    """The run whose processes it serves now."""

    def serve(self, stopping: list[int]) -> None:
        k = keys_of(self.host.name)
        with zenoh.open(router_config(self.hosts, self.host, connect=self.hosts.harness)) as session:
            inbox = bus.Inbox(session, k["start"], k["stop"])
            token = session.liveliness().declare_token(k["alive"])
            print(
                f"worker {self.host.name}: router {self.host.endpoint}, harness {self.hosts.harness.endpoint}",
                file=sys.stderr,
            )
            supervisor: Supervisor | None = None
            try:
                while not stopping:
                    try:
                        r = inbox.get(POLL_S)
                    except bus.BusTimeout:
                        if supervisor is not None:
                            supervisor.poll()
                        continue
                    supervisor = self._handle(session, k, r, supervisor)
            finally:
                if supervisor is not None:
                    supervisor.shutdown()
                token.undeclare()

    def _handle(
        self, session: zenoh.Session, k: dict, r: bus.Received, supervisor: Supervisor | None
    ) -> Supervisor | None:
        def report(e: ProcessEvent) -> None:
            event = {"name": e.name, "kind": e.kind, "pid": e.pid, "returncode": e.returncode}
            session.put(k["event"], json.dumps(event).encode())

        try:
            command = json.loads(r.payload)
        except ValueError:
            print(f"worker {self.host.name}: refused a message on {r.key}: not JSON", file=sys.stderr)
            return supervisor
        if r.key == k["stop"]:
            if supervisor is not None:
                supervisor.shutdown()
            session.put(k["event"], json.dumps({"kind": "stopped", "run": command.get("run")}).encode())
            return None
        run = str(command.get("run", "run"))
        if supervisor is not None and run != self._run:
            supervisor.shutdown()  # a new run: whatever the last one left goes first
            supervisor = None
        self._run = run
        run_logs = self.logs / run
        run_logs.mkdir(parents=True, exist_ok=True)
        supervisor = supervisor if supervisor is not None else Supervisor(report)
        for item in command.get("processes", []):
            try:
                supervisor.start(checked_spec(item, run_logs))
            except (ConfigError, ProcessError) as exc:
                print(f"worker {self.host.name}: refused {item!r}: {exc}", file=sys.stderr)
                session.put(
                    k["event"], json.dumps({"kind": "refused", "name": str(item)[:80], "reason": str(exc)}).encode()
                )
        return supervisor


class Workers:
    """The harness's side: hands each host its processes, and hears their starts and exits.

    Args:
        session: the harness's router session (the workers' routers connect to it).
        on_event: called with each process start and exit a worker reports.
    """

    def __init__(
        self, session: zenoh.Session, hosts: Hosts, run: str, on_event: Callable[[ProcessEvent], None]
    ) -> None:
        self.session, self.hosts, self.run = session, hosts, run
        self.on_event = on_event
        self._events = bus.Inbox(session, "workers/*/event")
        self._started: set[str] = set()

    def start(self, host: Host, specs: list[ProcessSpec]) -> None:
        """Wait for ``host``'s worker (``START_TIMEOUT_S``), then send it its processes."""
        k = keys_of(host.name)
        deadline = time.monotonic() + START_TIMEOUT_S
        while not list(self.session.liveliness().get(k["alive"], timeout=1.0)):
            if time.monotonic() > deadline:
                raise ProcessError(
                    f"no worker {host.name!r} at {host.endpoint} after {START_TIMEOUT_S:g} s: "
                    f"start `swarm worker --hosts {self.hosts.source} --name {host.name}` there"
                )
        payload = {"run": self.run, "processes": [{"name": s.name, "argv": list(s.argv)} for s in specs]}
        self.session.put(k["start"], json.dumps(payload).encode())
        self._started.add(host.name)

    def poll(self) -> list[ProcessEvent]:
        """The exits the workers reported since the last call (starts go to ``on_event``)."""
        out = []
        for r in self._events.drain():
            e = _event(r)
            if isinstance(e, ProcessEvent):
                self.on_event(e)
                if e.kind == "exited":
                    out.append(e)
        return out

    def stop(self) -> None:
        """Tell every worker that started processes to stop them; wait until each says so."""
        waiting = set(self._started)
        for name in waiting:
            self.session.put(keys_of(name)["stop"], json.dumps({"run": self.run}).encode())
        deadline = time.monotonic() + STOP_TIMEOUT_S
        while waiting and time.monotonic() < deadline:
            try:
                r = self._events.get(POLL_S)
            except bus.BusTimeout:
                continue
            e = _event(r)
            if isinstance(e, ProcessEvent):
                self.on_event(e)
            elif e == "stopped":
                waiting.discard(r.key.split("/")[1])
        self._started = waiting


def _event(r: bus.Received) -> ProcessEvent | str | None:
    """A worker's report: a process's start or exit, or another kind by name ("stopped",
    "refused"); None if it is not one."""
    try:
        e = json.loads(r.payload)
        if e.get("kind") in ("started", "exited"):
            return ProcessEvent(str(e["name"]), e["kind"], int(e["pid"]), e.get("returncode"))
        return str(e.get("kind"))
    except (ValueError, KeyError, TypeError, AttributeError):
        return None


def main(argv: list[str]) -> int:
    """``swarm worker --hosts FILE --name NAME [--logs DIR]``."""
    import argparse

    parser = argparse.ArgumentParser(prog="swarm worker", description="serve this host's share of runs")
    parser.add_argument("--hosts", type=Path, required=True, help="the hosts file (docs/hosts.md)")
    parser.add_argument("--name", required=True, help="this host's name in it")
    parser.add_argument("--logs", type=Path, default=Path("worker-logs"), help="the processes' logs, per run")
    args = parser.parse_args(argv)
    from harness.run.hosts import load_hosts

    try:
        hosts = load_hosts(args.hosts)
        host = hosts.by_name(args.name)
    except ConfigError as exc:
        print(exc, file=sys.stderr)
        return 2
    stopping: list[int] = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, _: stopping.append(signum))
    Worker(hosts, host, args.logs).serve(stopping)
    return 0
