"""``swarm rerun FILE``: run the scenario a recording holds again, in lockstep, and diff the runs.

Everything comes from the file: the scenario (the ``scenario.toml`` attachment), the seed, the
duration and the process grouping (the ``run`` metadata), and the policy (the ``policy/<name>``
attachment, so that a re-run flies the weights the recording flew, even after the bundled policy
has changed). What may differ is the code: a re-run that differs means the software now behaves
differently on that recording. Only lockstep recordings are repeatable; a run on the wall clock
(or with a real autopilot) is checked with process replay instead (``swarm replay --process``).
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

from contracts.errors import ConfigError
from harness.recording.diff import DEFAULT_IGNORE, EXACT, DiffResult, Tolerance, diff
from harness.recording.reader import RecordedRun, RecordingError, recorded_run
from harness.run.command import RunOptions, run_scenario
from harness.run.execute import EXIT_COMPLETED
from harness.run.firmware import FirmwareBinaries

EXIT_EQUAL, EXIT_DIFFERENT = 0, 1


def rerunnable(path: Path) -> RecordedRun:
    """The run facts of ``path``; ``ConfigError`` if it cannot be re-run (and why)."""
    try:
        recorded = recorded_run(path)
    except RecordingError as exc:
        raise ConfigError(str(exc)) from None
    if not recorded.facts.lockstep:
        raise ConfigError(
            f"{path}: recorded on the wall clock, which no re-run repeats; check an agent against it "
            f"with: swarm replay {path} --process agent --id N"
        )
    recorded.scenario  # noqa: B018 - parsed now: a scenario that is not valid stops the re-run before it starts
    return recorded


def rerun(
    path: Path,
    out: Path | None = None,
    tolerance: Tolerance = EXACT,
    ignore: tuple[str, ...] = DEFAULT_IGNORE,
    full_diff: Path | None = None,
    quiet: bool = True,
    group_size: int | None = None,
    firmware: FirmwareBinaries | None = None,
) -> int:
    """Re-run ``path`` into ``out`` (a temporary file when None), print the diff; the exit code:
    0 equal within tolerance, 1 different, 2 not re-runnable, 3 the re-run failed. ``firmware``:
    the binary of firmware vehicles that name none (``swarm run --firmware``)."""
    try:
        recorded = rerunnable(path)
    except ConfigError as exc:
        print(f"swarm rerun: {exc}", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="swarm-rerun-") as tmp:
        result = rerun_into(
            recorded,
            path,
            out if out is not None else Path(tmp) / path.name,
            tolerance,
            ignore,
            quiet,
            group_size,
            firmware,
        )
        if isinstance(result, int):
            return result
    print(result.report())
    if full_diff is not None:
        result.write_jsonl(full_diff)
        print(f"full diff: {full_diff}")
    return EXIT_EQUAL if result.equal else EXIT_DIFFERENT


def rerun_into(
    recorded: RecordedRun,
    original: Path,
    out: Path,
    tolerance: Tolerance = EXACT,
    ignore: tuple[str, ...] = DEFAULT_IGNORE,
    quiet: bool = True,
    group_size: int | None = None,
    firmware: FirmwareBinaries | None = None,
) -> DiffResult | int:
    """Run ``recorded`` into ``out`` and diff it against ``original``; the run's exit code if it failed."""
    with tempfile.TemporaryDirectory(prefix="swarm-policy-") as tmp:
        source = None if recorded.policy_bytes is None else Path(recorded.policy(Path(tmp)))
        options = RunOptions(
            seed=recorded.facts.seed,
            realtime=False,
            quiet=quiet,
            run_id=recorded.facts.run_id,
            group_size=group_size or recorded.facts.group_size,
            policy_source=source,
            firmware=firmware or FirmwareBinaries(),
        )
        code = run_scenario(recorded.scenario, recorded.text, out, options)
    if code != EXIT_COMPLETED:
        return code
    return diff(original, out, tolerance, ignore)
