"""The ``swarm`` subcommands that work on recordings: info, doctor, diff, rerun, replay, plot, export."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from harness.cli.options import add_firmware_options, firmware_binaries

if TYPE_CHECKING:
    from harness.recording.diff import Tolerance

EXIT_USAGE = 2


def add_commands(sub: argparse._SubParsersAction) -> None:
    info = sub.add_parser("info", help="what a recording holds: duration, topics, metadata, attachments")
    info.add_argument("file", type=Path)
    info.set_defaults(func=_info)
    doctor = sub.add_parser("doctor", help="check a recording's structure, CRCs, indexes, schemas and time order")
    doctor.add_argument("file", type=Path)
    doctor.add_argument(
        "--recover",
        type=Path,
        metavar="OUT",
        help="rewrite every readable message, metadata record and attachment into a valid OUT",
    )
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
    add_firmware_options(rerun)
    _add_diff_options(rerun, exact=True)
    rerun.set_defaults(func=_rerun)
    _add_replay(sub)
    plot = sub.add_parser("plot", help="paths, speeds, commanded vs actual velocity, separation of a recording (PNG)")
    plot.add_argument("file", type=Path)
    plot.add_argument("--out", type=Path, help="the PNG (default: FILE with .png)")
    plot.set_defaults(func=_plot)
    export = sub.add_parser(
        "export", help="export a recording's MAVLink traffic: a .tlog per vehicle, or decoded for Foxglove"
    )
    export.add_argument("file", type=Path)
    export.add_argument("--tlog", type=Path, metavar="DIR", help="write DIR/vehicle_<i>.tlog")
    export.add_argument(
        "--mavlink-json",
        type=Path,
        metavar="OUT",
        help="write OUT.mcap: every MAVLink message decoded, a JSON topic (and schema) per type",
    )
    export.set_defaults(func=_export)


def _add_replay(sub: argparse._SubParsersAction) -> None:
    r = sub.add_parser(
        "replay",
        help="publish a recording on Zenoh with its timing (like ros2 bag play); or, with "
        "--process agent --id N, feed one agent its recorded inputs and diff its outputs",
    )
    r.add_argument("file", type=Path)
    play = r.add_argument_group("playback on Zenoh")
    where = play.add_mutually_exclusive_group()
    where.add_argument(
        "--listen",
        default="tcp/127.0.0.1:7447",
        metavar="ENDPOINT",
        help="be a router on this endpoint (default tcp/127.0.0.1:7447, zenohd's port)",
    )
    where.add_argument("--connect", metavar="ENDPOINT", help="join the router at this endpoint instead")
    play.add_argument("--run", metavar="ID", help="publish under swarm/ID/ instead of the recorded run's prefix")
    play.add_argument("--rate", type=float, default=1.0, help="speed factor (default 1)")
    play.add_argument("--loop", action="store_true", help="play again from the start at the end, until Ctrl-C")
    play.add_argument(
        "--topics",
        nargs="+",
        default=[],
        metavar="GLOB",
        help="only these topics (globs; full names or relative to swarm/<run>/)",
    )
    play.add_argument("--start", type=float, default=0.0, metavar="S", help="skip the first S seconds")
    play.add_argument(
        "--clock",
        type=float,
        default=0.0,
        metavar="HZ",
        help="publish the playback time on swarm/<run>/replay/clock at HZ",
    )
    play.add_argument(
        "--paused",
        action="store_true",
        help="start paused (commands: pause, resume, toggle, step, quit on swarm/<run>/replay/control or the terminal)",
    )
    play.add_argument(
        "--wait-for",
        choices=("any", "all", "none"),
        default="any",
        help="wait for subscribers of any replayed key (default), all of them, or none",
    )
    play.add_argument("--wait", type=float, default=30.0, metavar="S", help="wait for subscribers at most S s")
    proc = r.add_argument_group("process replay")
    proc.add_argument("--process", choices=("agent",), help="replay one process on its recorded inputs")
    proc.add_argument("--id", type=int, help="which agent")
    proc.add_argument("--policy", help="an actor file or builtin:NAME instead of the recorded policy")
    proc.add_argument("--out", type=Path, help="also write the replayed outputs as a recording")
    _add_diff_options(proc, exact=True)
    r.set_defaults(func=_replay)


def _add_diff_options(p: argparse._ActionsContainer, exact: bool = False) -> None:
    """``exact``: floats must be equal to the bit by default (a re-run, a process replay)."""
    from harness.recording.diff import DEFAULT_IGNORE, EXACT, Tolerance

    default = EXACT if exact else Tolerance()
    p.add_argument(
        "--abs-tol", type=float, default=default.abs_tol, help=f"absolute float tolerance (default {default.abs_tol:g})"
    )
    p.add_argument(
        "--rel-tol", type=float, default=default.rel_tol, help=f"relative float tolerance (default {default.rel_tol:g})"
    )
    p.add_argument(
        "--ignore",
        action="append",
        default=[],
        metavar="TOPIC[:FIELD]",
        help="skip a topic or a field (globs; topics relative to swarm/<run>/, e.g. "
        "'agent/*/state:command*'); "
        f"added to the defaults: {', '.join(DEFAULT_IGNORE)}",
    )
    p.add_argument("--full-diff", type=Path, metavar="FILE", help="write every difference here (JSON lines)")


def _tolerance(args: argparse.Namespace) -> Tolerance:
    from harness.recording.diff import Tolerance

    return Tolerance(args.abs_tol, args.rel_tol)


def _info(args: argparse.Namespace) -> int:
    from harness.recording.inspection import info
    from harness.recording.reader import RecordingError

    try:
        print(info(args.file))
    except RecordingError as exc:
        print(f"swarm info: {exc}", file=sys.stderr)
        return 1
    return 0


def _doctor(args: argparse.Namespace) -> int:
    from harness.recording.inspection import doctor
    from harness.recording.writer import recover

    if not args.file.is_file():
        print(f"swarm doctor: {args.file}: no such file", file=sys.stderr)
        return EXIT_USAGE
    found = doctor(args.file)
    print(f"{args.file}: {found.report()}")
    if args.recover is None:
        return 0 if found.ok else 1
    report = recover(args.file, args.recover)
    state = "complete" if report.complete else "truncated"
    print(
        f"recovered ({state} source): {report.messages} messages on {report.channels} channels, "
        f"{report.metadata} metadata records, {report.attachments} attachments -> {args.recover}"
    )
    again = doctor(args.recover)
    print(f"{args.recover}: {again.report()}")
    return 0 if again.ok else 1


def _diff(args: argparse.Namespace) -> int:
    from harness.recording.diff import DEFAULT_IGNORE, diff
    from harness.recording.reader import RecordingError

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
    from harness.recording.diff import DEFAULT_IGNORE
    from harness.run.rerun import rerun

    return rerun(
        args.file,
        args.out,
        _tolerance(args),
        DEFAULT_IGNORE + tuple(args.ignore),
        args.full_diff,
        quiet=not args.progress,
        group_size=args.group,
        firmware=firmware_binaries(args, os.environ),
    )


def _replay(args: argparse.Namespace) -> int:
    from contracts.errors import ConfigError
    from harness.recording.reader import RecordingError

    try:
        return _process_replay(args) if args.process else _playback(args)
    except (ConfigError, RecordingError) as exc:
        print(f"swarm replay: {exc}", file=sys.stderr)
        return EXIT_USAGE


def _process_replay(args: argparse.Namespace) -> int:
    from harness.recording.diff import DEFAULT_IGNORE
    from harness.recording.process_replay import compare, replay_agent, write_outputs
    from harness.recording.reader import Recording

    if args.id is None:
        print("swarm replay: --process agent needs --id N", file=sys.stderr)
        return EXIT_USAGE
    replayed = replay_agent(args.file, args.id, args.policy)
    result = compare(replayed, args.file, _tolerance(args), DEFAULT_IGNORE + tuple(args.ignore))
    print(result.report())
    print(
        f"largest difference of the commanded velocity: {replayed.max_command_difference():.6g} m/s "
        f"({'tick by tick' if replayed.lockstep else 'decision by decision, wall clock'})"
    )
    if args.full_diff is not None:
        result.write_jsonl(args.full_diff)
        print(f"full diff: {args.full_diff}")
    if args.out is not None:
        with Recording(args.file) as rec:
            write_outputs(replayed, args.out, rec.run_prefix())
        print(f"replayed outputs: {args.out}")
    return 0 if result.equal else 1


def _playback(args: argparse.Namespace) -> int:
    import signal

    from harness.recording.playback import PlaybackOptions, play_file

    options = PlaybackOptions(
        rate=args.rate,
        loop=args.loop,
        topics=tuple(args.topics),
        start_s=args.start,
        paused=args.paused,
        clock_hz=args.clock,
        wait_for=args.wait_for,
        wait_s=args.wait,
        run_id=args.run,
    )
    stopping: list[int] = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, _: stopping.append(signum))
    endpoint = args.connect or args.listen
    role = "connected to" if args.connect else "listening on"
    stats = play_file(
        args.file,
        endpoint,
        router=args.connect is None,
        options=options,
        stopping=lambda: bool(stopping),
        interactive=sys.stdin.isatty(),
        ready=lambda: print(f"swarm replay: {args.file}, {role} {endpoint}", file=sys.stderr, flush=True),
    )
    if stats.unmatched:
        print(f"no subscriber when playback began: {', '.join(stats.unmatched)}", file=sys.stderr)
    total = sum(stats.published.values())
    print(
        f"published {total} messages on {len(stats.published)} keys (waited {stats.waited_s:.1f} s for "
        f"subscribers, {stats.loops} loops done)"
    )
    return 130 if stopping else 0


def _plot(args: argparse.Namespace) -> int:
    from harness.recording.plots import plot_flight
    from harness.recording.reader import RecordingError

    out = args.out or args.file.with_suffix(".png")
    try:
        data = plot_flight(args.file, out)
    except RecordingError as exc:
        print(f"swarm plot: {exc}", file=sys.stderr)
        return EXIT_USAGE
    print(f"{out}: {data.position_ne.shape[1]} vehicles over {data.t_s[-1] - data.t_s[0]:.1f} s")
    return 0


def _export(args: argparse.Namespace) -> int:
    from harness.recording.mavlink_json import export_mavlink_json
    from harness.recording.reader import RecordingError
    from harness.recording.tlog import export_tlogs

    if args.tlog is None and args.mavlink_json is None:
        print("swarm export: say --tlog DIR, --mavlink-json OUT.mcap, or both", file=sys.stderr)
        return EXIT_USAGE
    written: dict = {}
    try:
        if args.tlog is not None:
            written = export_tlogs(args.file, args.tlog)
        if args.mavlink_json is not None:
            counts = export_mavlink_json(args.file, args.mavlink_json)
    except (RecordingError, OSError) as exc:
        print(f"swarm export: {exc}", file=sys.stderr)
        return EXIT_USAGE
    for index, path in written.items():
        print(f"vehicle {index}: {path} ({path.stat().st_size:,} bytes)")
    if args.mavlink_json is not None:
        print(f"{args.mavlink_json}: {sum(counts.values()):,} messages on {len(counts)} topics")
        written = written or counts
    return 0 if written else 1
