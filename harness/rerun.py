"""``swarm rerun FILE``: run the scenario a recording holds again, in lockstep, and diff the runs.

Everything comes from the file: the scenario (the ``scenario.toml`` attachment), the seed, the
duration and the process grouping (the ``run`` metadata), and the policy (the ``policy/<name>``
attachment, so that a re-run flies the weights the recording flew, even after the bundled policy
has changed). What may differ is the code: a re-run that differs means the software now behaves
differently on that recording. Only lockstep recordings are repeatable; a run on the wall clock
(or with a real autopilot) is checked with process replay instead (``swarm replay --process``).
"""

from __future__ import annotations

import dataclasses
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from harness.diff import DEFAULT_IGNORE, DEFAULT_TOLERANCE, DiffResult, Tolerance, diff
from harness.errors import ConfigError
from harness.reader import Recording, RecordingError
from harness.run import EXIT_COMPLETED
from harness.runner import RunOptions, run_scenario
from harness.scenario import Scenario, parse_scenario

EXIT_EQUAL, EXIT_DIFFERENT = 0, 1
POLICY_PREFIX = "policy/"
SCENARIO_ATTACHMENT = "scenario.toml"


@dataclass(frozen=True)
class RecordedRun:
    """What a recording says about how to run it again."""

    scenario: Scenario
    text: str
    """The scenario file as attached."""
    seed: int
    group_size: int
    run_id: str
    policy_name: str | None
    """The attached actor file's name (None: a built-in controller, nothing attached)."""
    policy_bytes: bytes | None


def recorded_run(path: str | Path) -> RecordedRun:
    """Read a recording's run facts; ``ConfigError`` if it cannot be re-run (and why)."""
    try:
        with Recording(path) as rec:
            run = rec.metadata().get("run")
            attachments = rec.attachments()
    except RecordingError as exc:
        raise ConfigError(str(exc)) from None
    if run is None or SCENARIO_ATTACHMENT not in attachments:
        raise ConfigError(f"{path}: no run metadata or scenario attachment; not a recording of swarm run")
    if run.get("clock") != "lockstep":
        raise ConfigError(f"{path}: recorded on the wall clock, which no re-run repeats; check an agent against it "
                          f"with: swarm replay {path} --process agent --id N")
    text = attachments[SCENARIO_ATTACHMENT].data.decode()
    scenario = parse_scenario(text, source=f"{path}:{SCENARIO_ATTACHMENT}")
    if "duration_s" in run:
        scenario = dataclasses.replace(scenario, duration_s=float(run["duration_s"]))
    policies = [a for name, a in attachments.items() if name.startswith(POLICY_PREFIX)]
    policy = policies[0] if policies else None
    return RecordedRun(scenario, text, int(run["seed"]), int(run.get("group_size", "1")), run["run_id"],
                       policy.name.removeprefix(POLICY_PREFIX) if policy else None,
                       policy.data if policy else None)


def rerun(path: Path, out: Path | None = None, tolerance: Tolerance = DEFAULT_TOLERANCE,
          ignore: tuple[str, ...] = DEFAULT_IGNORE, full_diff: Path | None = None, quiet: bool = True,
          group_size: int | None = None) -> int:
    """Re-run ``path`` into ``out`` (a temporary file when None), print the diff; the exit code:
    0 equal within tolerance, 1 different, 2 not re-runnable, 3 the re-run failed."""
    try:
        recorded = recorded_run(path)
    except ConfigError as exc:
        print(f"swarm rerun: {exc}", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="swarm-rerun-") as tmp:
        result = rerun_into(recorded, path, out if out is not None else Path(tmp) / path.name, tolerance, ignore,
                            quiet, group_size)
        if isinstance(result, int):
            return result
    print(result.report())
    if full_diff is not None:
        result.write_jsonl(full_diff)
        print(f"full diff: {full_diff}")
    return EXIT_EQUAL if result.equal else EXIT_DIFFERENT


def rerun_into(recorded: RecordedRun, original: Path, out: Path, tolerance: Tolerance = DEFAULT_TOLERANCE,
               ignore: tuple[str, ...] = DEFAULT_IGNORE, quiet: bool = True,
               group_size: int | None = None) -> DiffResult | int:
    """Run ``recorded`` into ``out`` and diff it against ``original``; the run's exit code if it failed."""
    with tempfile.TemporaryDirectory(prefix="swarm-policy-") as tmp:
        source = None
        if recorded.policy_bytes is not None:
            source = Path(tmp) / recorded.policy_name
            source.write_bytes(recorded.policy_bytes)
        options = RunOptions(seed=recorded.seed, realtime=False, quiet=quiet, run_id=recorded.run_id,
                             group_size=group_size or recorded.group_size, policy_source=source)
        code = run_scenario(recorded.scenario, recorded.text, out, options)
    if code != EXIT_COMPLETED:
        return code
    return diff(original, out, tolerance, ignore)
