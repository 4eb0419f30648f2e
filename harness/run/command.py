"""``swarm run`` from the command line: resolve the scenario, plan, execute, report.

Exit codes: 0 the run completed (successful or not: the summary says), 2 the scenario or the
options are invalid (nothing was started), 3 the harness failed (a process died or stalled),
130 interrupted (the recording is still finalized).
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import shutil
import signal
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from agents.scenario import Scenario
from contracts.errors import ConfigError
from harness.run.execute import EXIT_COMPLETED, Outcome, execute
from harness.run.firmware import FirmwareBinaries
from harness.run.hosts import Hosts, load_hosts
from harness.run.launch import make_plan
from harness.scenarios.bundled import resolve

EXIT_CONFIG = 2


def run_command(
    scenario_arg: str,
    seed: int | None = None,
    out: Path | None = None,
    summary: Path | None = None,
    realtime: bool = False,
    duration_s: float | None = None,
    group_size: int | None = None,
    cores: int | None = None,
    quiet: bool = False,
    hosts: Path | None = None,
    firmware: FirmwareBinaries | None = None,
) -> int:
    try:
        scenario, text = resolve(scenario_arg)
        spread = None if hosts is None else load_hosts(hosts)
        if cores is not None and cores < 1:
            raise ConfigError(f"--cores must be >= 1, got {cores}")
        if duration_s is not None:
            if not duration_s > 0:
                raise ConfigError(f"--duration must be > 0, got {duration_s}")
            scenario = dataclasses.replace(scenario, duration_s=duration_s)
    except ConfigError as exc:
        print(exc, file=sys.stderr)
        return EXIT_CONFIG
    out = out if out is not None else Path("runs") / f"{scenario.name}.mcap"
    options = RunOptions(
        seed=seed,
        realtime=realtime or None,
        group_size=group_size,
        cores=cores,
        quiet=quiet,
        hosts=spread,
        firmware=firmware or FirmwareBinaries(),
    )
    return run_scenario(scenario, text, out, options, summary)


@dataclass(frozen=True)
class RunOptions:
    """How to run a scenario, beyond the scenario file."""

    seed: int | None = None
    """None: the scenario's."""
    realtime: bool | None = None
    """None: the scenario's clock."""
    group_size: int | None = None
    """Vehicles per process; None: chosen for ``cores`` (``harness.run.grouping``)."""
    cores: int | None = None
    """The cores auto grouping sizes for; None: those this process may run on."""
    quiet: bool = False
    run_id: str | None = None
    """The key prefix swarm/RUN/; None: from the scenario's name."""
    policy_source: Path | None = None
    """An actor file to run instead of the scenario's policy (see ``Plan.policy_source``)."""
    hosts: Hosts | None = None
    """Which machines run which processes; None: all on this one."""
    firmware: FirmwareBinaries = FirmwareBinaries()
    """The firmware of vehicles that name none (``harness.run.firmware``; the CLI: ``--firmware``,
    ``--px4``, ``$ARDUPILOT_SITL``, ``$PX4_SITL``)."""


MIN_FREE_BYTES = 64 * 1024 * 1024
"""A run is not started with less free space where its recording goes (a minute of a 50-vehicle
swarm takes about 10 MB; docs/benchmarks.md)."""
PROBE_BYTES = 64 * 1024


def check_output(out: Path) -> None:
    """Fail before anything starts if the recording cannot be written: its directory cannot be
    made, the file cannot be written (a read-only disk, a full one, a directory in its place), or
    less than MIN_FREE_BYTES are free there. ``ConfigError`` names the path and the reason."""
    if out.parent.exists() and not out.parent.is_dir():
        raise ConfigError(f"cannot write the recording {out}: {out.parent} is a file, not a directory")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"cannot make the recording's directory {out.parent}: {exc.strerror or exc}") from None
    existed = out.exists()
    try:
        with open(out, "ab") as f:
            f.write(bytes(PROBE_BYTES))
            f.flush()
            os.fsync(f.fileno())
    except OSError as exc:
        raise ConfigError(f"cannot write the recording {out}: {exc.strerror or exc}") from None
    finally:
        if not existed and out.is_file():
            out.unlink()
    free = shutil.disk_usage(out.parent).free
    if free < MIN_FREE_BYTES:
        raise ConfigError(
            f"only {free / 2**20:.1f} MiB free in {out.parent}: a run needs at least {MIN_FREE_BYTES // 2**20} MiB"
        )


def run_scenario(
    scenario: Scenario, text: str, out: Path, options: RunOptions = RunOptions(), summary: Path | None = None
) -> int:
    """Run ``scenario`` (``text``: its file, attached to the recording ``out``) and report; the
    exit code of ``swarm run``. Ctrl-C and SIGTERM stop the run (the recording is finished)."""
    try:
        check_output(out)
    except ConfigError as exc:
        print(exc, file=sys.stderr)
        return EXIT_CONFIG
    stopping: list[int] = []
    previous = {
        sig: signal.signal(sig, lambda signum, _: stopping.append(signum)) for sig in (signal.SIGINT, signal.SIGTERM)
    }
    try:
        with tempfile.TemporaryDirectory(prefix="swarm-") as tmp:
            scenario_file = Path(tmp) / "scenario.toml"
            scenario_file.write_text(text)
            try:
                plan = make_plan(
                    scenario,
                    scenario_file,
                    out,
                    run_id=options.run_id or _run_id(scenario.name),
                    seed=options.seed,
                    realtime=options.realtime,
                    epoch_ns=time.time_ns(),
                    group_size=options.group_size,
                    cores=options.cores,
                    policy_source=options.policy_source,
                    hosts=options.hosts,
                    firmware=options.firmware,
                )
            except ConfigError as exc:
                print(exc, file=sys.stderr)
                return EXIT_CONFIG
            clock = "real time" if plan.realtime else "lockstep"
            print(
                f"swarm run {scenario.name}: {len(scenario.vehicles)} vehicles, {clock}, seed {plan.seed}, "
                f"{plan.grouping.why} -> {out}",
                file=sys.stderr,
                flush=True,
            )
            outcome = execute(plan, lambda: bool(stopping), progress=None if options.quiet else sys.stderr)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    report(outcome, summary, plan.logs)
    return outcome.exit_code


def report(outcome: Outcome, summary_path: Path | None, logs: Path) -> None:
    s = outcome.summary
    if outcome.exit_code != EXIT_COMPLETED:
        print(f"run failed: {outcome.error}", file=sys.stderr)
    if s is not None:
        verdict = "SUCCESS" if s["success"] else f"FAILED ({'; '.join(s['failed'])})"
        t = s["time_to_success_s"]
        print(
            f"{verdict}: {s['scenario']} ended by {s['end']} after {s['simulated_s']:.1f} s "
            f"simulated ({_num(s['real_time_factor'], '.1f')}x real time)"
        )
        print(
            f"  time to success {_num(t, '.1f')} s, arrival spread {_num(s['arrival_spread_s'], '.1f')} s, "
            f"min separation {_num(s['min_separation_m'], '.2f')} m, collisions {s['collisions']}, "
            f"max speed {s['max_speed_mps']:.2f} m/s, smoothness {_num(s['smoothness_mps'], '.3f')} m/s"
        )
        for line in fault_lines(s):
            print(line)
        refused = s.get("refused_bus_messages") or {}
        if refused:
            reasons = ", ".join(f"{n} {why}" for why, n in sorted(refused.items()))
            print(f"  refused from the bus: {sum(refused.values())} ({reasons})")
        if summary_path is not None:
            summary_path.write_text(json.dumps(s, indent=2) + "\n")
    print(f"  logs: {logs}", file=sys.stderr)


def fault_lines(s: dict) -> list[str]:
    """The summary's faults, what they cost, and what was recovered of a killed recorder."""
    if not s.get("faults"):
        return []
    names = [f"{f['action']} {f.get('process', '')} {f['vehicles'] or ''} at {f['at_s']:g} s" for f in s["faults"]]
    lines = ["  faults: " + "; ".join(" ".join(n.split()) for n in names)]
    lost = s["lost"]
    if lost["agents"] or lost["vehicles"]:
        left = len(s["vehicles"]) - len(set(lost["agents"]) | set(lost["vehicles"]))
        lines.append(
            f"  lost: agents {lost['agents']}, vehicles {lost['vehicles']}; scored on the {left} "
            f"of {len(s['vehicles'])} left whole"
        )
    if "recorder_killed_s" in s:
        got = s.get("recovered") or {}
        lines.append(
            f"  recorder killed at {s['recorder_killed_s']:g} s: {got.get('messages', 0)} messages recovered "
            f"(the killed file: {got.get('killed_file', '-')})"
        )
    return lines


def _num(x: float | None, fmt: str) -> str:
    return "-" if x is None else format(x, fmt)


def _run_id(name: str) -> str:
    """The key prefix: the scenario's name (runs are kept apart by their own routers, not names)."""
    return re.sub(r"[^A-Za-z0-9_-]", "_", name) or "run"
