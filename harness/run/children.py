"""The processes of one run: started in order, each group up before the next, watched while the
run lasts (an exit the timeline did not cause fails the run: ``faults`` knows which it caused),
stopped by escalation at its end.

The recorder has its own supervisor, stopped last, so that it records everyone's exit.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from functools import partial

import vehicles.dynamics.model
from contracts import bus, observation
from contracts.errors import HarnessError, ProcessError
from harness.recording.recorder import EXIT_CANNOT_WRITE
from harness.run.faults import FaultPlayer
from harness.run.firmware import wait_for_line
from harness.run.hosts import Host
from harness.run.launch import Plan
from harness.run.supervise import ProcessEvent, ProcessSpec, Supervisor
from harness.run.worker import Workers

Stopping = Callable[[], bool]
"""Asked between waits: True once the run should stop (a signal arrived)."""
START_TIMEOUT_S = 300.0
POLL_S = 0.2


class Interrupted(HarnessError):
    """The run was stopped by a signal (Ctrl-C)."""


class Children:
    """The run's processes, here and on other hosts (through their workers)."""

    def __init__(
        self, plan: Plan, presence: bus.Presence, workers: Workers | None, on_process: Callable[[ProcessEvent], None]
    ) -> None:
        self.plan = plan
        self.presence = presence
        self.workers = workers
        self.recorder = Supervisor(on_process)
        """The recorder's supervisor: stopped last, so that it records everyone's exit."""
        self.swarm = Supervisor(on_process)
        self.faults = FaultPlayer(plan, self.swarm, self.recorder)
        """The timeline's kills and freezes of these processes (and its other faults)."""

    def start(self, stopping: Stopping) -> None:
        """The recorder, the agents (their ports must be bound when the vehicles send), the
        vehicles; first the compiled code they all run, once here."""
        p = self.plan
        vehicles.dynamics.model.warm_up()
        observation.warm_up()
        self.recorder.start(p.recorder())
        self.await_alive({"recorder/0"}, stopping)

    def start_swarm(self, stopping: Stopping) -> None:
        """The firmware vehicles, the agents, then the emulated vehicles, each group alive first."""
        p = self.plan
        self._start_firmware(stopping)
        for ids in p.groups():
            self._start(p.agents(ids), p.host("agent", ids))
        self.await_alive({f"agent/{i}" for i in range(len(p.scenario.vehicles))}, stopping)
        for ids in p.emulated_groups():
            self._start(p.vehicles(ids), p.host("vehicle", ids))
        self.await_alive({f"vehicle/{i}" for ids in p.emulated_groups() for i in ids}, stopping)

    def _start_firmware(self, stopping: Stopping) -> None:
        """Each firmware vehicle's processes in order (ArduCopter's physics, then ArduCopter,
        which sends its first frame to the physics at once; PX4 alone), each up before the next
        starts and before its agent connects."""
        check = partial(self.check, stopping)
        for fw in self.plan.firmware:
            for spec, up in self.plan.firmware_processes(fw):
                assert spec.log_path is not None  # where it says that it is up
                self.swarm.start(spec)
                wait_for_line(spec.log_path, up, check)

    def _start(self, spec: ProcessSpec, host: Host | None) -> None:
        """A process here, or on its host through that host's worker."""
        if host is None:
            self.swarm.start(spec)
        else:
            assert self.workers is not None
            self.workers.start(host, [spec])

    def await_alive(self, names: set[str], stopping: Stopping) -> None:
        deadline = time.monotonic() + START_TIMEOUT_S
        while not names <= self.presence.alive:
            self.check(stopping)
            if time.monotonic() > deadline:
                missing = ", ".join(sorted(names - self.presence.alive))
                raise ProcessError(f"not ready after {START_TIMEOUT_S:g} s: {missing} (logs in {self.plan.logs})")
            self.presence.update(POLL_S)

    def check(self, stopping: Stopping) -> None:
        """Raise ``Interrupted`` once the run should stop, ``ProcessError`` for a child's exit."""
        if stopping():
            raise Interrupted("interrupted")
        remote = [] if self.workers is None else self.workers.poll()
        self.refuse_exits(self.recorder.poll() + self.swarm.poll() + remote)

    def refuse_exits(self, exits: list[ProcessEvent]) -> None:
        """A child's exit fails the run, unless the timeline killed it."""
        for e in exits:
            if e.name in self.faults.expected_exits:
                continue
            if e.name == "recorder" and e.returncode == EXIT_CANNOT_WRITE:
                raise ProcessError(f"the recorder cannot write {self.plan.out} (log: {self.log(e.name)})")
            raise ProcessError(f"{e.name} exited with code {e.returncode} (log: {self.log(e.name)})")

    def log(self, name: str) -> str:
        return str(self.plan.logs / (name.replace("/", "_") + ".log"))

    def stop_swarm(self) -> list[int]:
        """Stop every process but the recorder (by escalation); the pids that survived SIGKILL."""
        self.swarm.shutdown()
        if self.workers is not None:
            self.workers.stop()
        return self.swarm.survivors
