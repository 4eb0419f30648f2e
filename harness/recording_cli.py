"""The ``swarm`` subcommands that work on recordings: info, doctor, diff, rerun, replay, plot, export."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

EXIT_USAGE = 2


def add_commands(sub: argparse._SubParsersAction) -> None:
    info = sub.add_parser("info", help="what a recording holds: duration, topics, metadata, attachments")
    info.add_argument("file", type=Path)
    info.set_defaults(func=_info)
    doctor = sub.add_parser("doctor", help="check a recording's structure, CRCs, indexes, schemas and time order")
    doctor.add_argument("file", type=Path)
    doctor.add_argument("--recover", type=Path, metavar="OUT",
                        help="rewrite every readable message, metadata record and attachment into a valid OUT")
    doctor.set_defaults(func=_doctor)
    d = sub.add_parser("diff", help="compare two recordings topic by topic, field by field (exit 1 if they differ)")
    d.add_argument("a", type=Path)
    d.add_argument("b", type=Path)
    _add_diff_options(d)
    d.set_defaults(func=_diff)
    rerun = sub.add_parser("rerun", help="run a recording's scenario again (its seed and policy) and diff the runs")
    rerun.add_argument("file", type=Path)
    rerun.add_argument("--out", type=Path, help="keep the new recording here (default: a temporary file)")
    rerun.add_argument("--group", type=int, help="processes' group size (default: the recording's)")
    rerun.add_argument("--progress", action="store_true", help="show the run's progress lines")
    _add_diff_options(rerun)
    rerun.set_defaults(func=_rerun)


def _add_diff_options(p: argparse.ArgumentParser) -> None:
    from harness.diff import DEFAULT_IGNORE, Tolerance

    default = Tolerance()
    p.add_argument("--abs-tol", type=float, default=default.abs_tol,
                   help=f"absolute float tolerance (default {default.abs_tol:g})")
    p.add_argument("--rel-tol", type=float, default=default.rel_tol,
                   help=f"relative float tolerance (default {default.rel_tol:g})")
    p.add_argument("--ignore", action="append", default=[], metavar="TOPIC[:FIELD]",
                   help="skip a topic or a field (globs; topics relative to swarm/<run>/, e.g. "
                        "'agent/*/state:command*'); "
                        f"added to the defaults: {', '.join(DEFAULT_IGNORE)}")
    p.add_argument("--full-diff", type=Path, metavar="FILE", help="write every difference here (JSON lines)")


def _tolerance(args: argparse.Namespace):
    from harness.diff import Tolerance

    return Tolerance(args.abs_tol, args.rel_tol)


def _info(args: argparse.Namespace) -> int:
    from harness.inspection import info
    from harness.reader import RecordingError

    try:
        print(info(args.file))
    except RecordingError as exc:
        print(f"swarm info: {exc}", file=sys.stderr)
        return 1
    return 0


def _doctor(args: argparse.Namespace) -> int:
    from harness.inspection import doctor
    from harness.recording import recover

    if not args.file.is_file():
        print(f"swarm doctor: {args.file}: no such file", file=sys.stderr)
        return EXIT_USAGE
    found = doctor(args.file)
    print(f"{args.file}: {found.report()}")
    if args.recover is None:
        return 0 if found.ok else 1
    report = recover(args.file, args.recover)
    state = "complete" if report.complete else "truncated"
    print(f"recovered ({state} source): {report.messages} messages on {report.channels} channels, "
          f"{report.metadata} metadata records, {report.attachments} attachments -> {args.recover}")
    again = doctor(args.recover)
    print(f"{args.recover}: {again.report()}")
    return 0 if again.ok else 1


def _diff(args: argparse.Namespace) -> int:
    from harness.diff import DEFAULT_IGNORE, diff
    from harness.reader import RecordingError

    try:
        result = diff(args.a, args.b, _tolerance(args), DEFAULT_IGNORE + tuple(args.ignore))
    except RecordingError as exc:
        print(f"swarm diff: {exc}", file=sys.stderr)
        return EXIT_USAGE
    print(result.report())
    if args.full_diff is not None:
        result.write_jsonl(args.full_diff)
        print(f"full diff: {args.full_diff}")
    return 0 if result.equal else 1


def _rerun(args: argparse.Namespace) -> int:
    from harness.diff import DEFAULT_IGNORE
    from harness.rerun import rerun

    return rerun(args.file, args.out, _tolerance(args), DEFAULT_IGNORE + tuple(args.ignore), args.full_diff,
                 quiet=not args.progress, group_size=args.group)
