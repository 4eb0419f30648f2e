"""The ``swarm`` command line."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from agents.policies import BASELINES
from contracts import __version__
from harness.cli.options import add_firmware_options, firmware_binaries, group_size


def build_parser() -> argparse.ArgumentParser:
    from harness.cli import recordings as recording_cli
    from vehicles.cli import BACKENDS
    from vehicles.config import VehicleProcessConfig

    parser = argparse.ArgumentParser(prog="swarm", description="MAVLink swarm co-simulation harness.")
    parser.add_argument("--version", action="version", version=f"swarm {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    vehicle = sub.add_parser(
        "vehicle",
        help="run one emulated vehicle (as python -m vehicles), or ArduPilot SITL's physics (--backend)",
    )
    vehicle.add_argument(
        "--backend",
        choices=BACKENDS,
        default=BACKENDS[0],
        help="mavlink: the emulated autopilot (default); ardupilot-json: the model as ArduPilot SITL's physics, "
        "with its own options (swarm vehicle --backend ardupilot-json --help)",
    )
    VehicleProcessConfig.add_arguments(vehicle)
    vehicle.set_defaults(func=_vehicle)
    check = sub.add_parser("check", help="validate a scenario file (or a bundled scenario by name)")
    check.add_argument("scenario", nargs="?", default="demo", help="a .toml file or a bundled name (default: demo)")
    check.set_defaults(func=_check)
    run = sub.add_parser("run", help="run a scenario: vehicles, agents and recorder as processes (default: the demo)")
    run.add_argument("scenario", nargs="?", default="demo", help="a .toml file or a bundled name (default: demo)")
    run.add_argument("--seed", type=int, help="override the scenario's seed")
    run.add_argument("--out", type=Path, help="the recording (default: runs/<scenario>.mcap)")
    run.add_argument("--summary", type=Path, help="also write the summary here as JSON")
    run.add_argument("--realtime", action="store_true", help="the wall clock instead of lockstep")
    run.add_argument("--duration", type=float, help="override the scenario's duration limit, simulated s")
    run.add_argument(
        "--group",
        type=group_size,
        default=None,
        metavar="K|auto",
        help="serve K vehicles per vehicle process and their K agents per agent process (lockstep); "
        "1: a process each; auto (the default): a process each while there are no more vehicles "
        "than cores, else as many groups as cores (the run's first line says which)",
    )
    run.add_argument(
        "--cores",
        type=int,
        metavar="N",
        help="the cores --group auto sizes the groups for (default: those this process may run on)",
    )
    run.add_argument("--quiet", action="store_true", help="no progress lines")
    add_firmware_options(run)
    run.add_argument(
        "--hosts", type=Path, help="spread the run over machines: a hosts file (docs/hosts.md); each runs swarm worker"
    )
    run.set_defaults(func=_run)
    worker = sub.add_parser("worker", help="serve this host's share of runs that span machines (docs/hosts.md)")
    worker.add_argument("--hosts", type=Path, required=True, help="the hosts file")
    worker.add_argument("--name", required=True, help="this host's name in it")
    worker.add_argument("--logs", type=Path, default=Path("worker-logs"), help="the processes' logs, per run")
    worker.set_defaults(func=_worker)
    train = sub.add_parser("train", help="train the agents' actor (MADDPG, centralized critic, curriculum)")
    _run_options(train, "TrainConfig fields (default: the paper's setup)", "runs/train")
    train.add_argument("--no-progress", action="store_true", help="no progress bar")
    train.set_defaults(func=_train)
    imitate = sub.add_parser("imitate", help="train the agents' actor to fly as a demonstrator does (DAgger; ORCA)")
    _run_options(imitate, "ImitationConfig fields (default: imitate ORCA)", "runs/imitate")
    imitate.set_defaults(func=_imitate)
    evaluate = sub.add_parser(
        "eval",
        help="fly the paper's scenarios, random swarms and symmetric conflicts in the batched environment "
        "(a shielded actor also without its shield)",
    )
    evaluate.add_argument(
        "--policy",
        action="append",
        help="an exported actor file, bundled:NAME or builtin:NAME; repeat it for several "
        "(default: the agents' default, bundled:navigation)",
    )
    evaluate.add_argument(
        "--baselines",
        default=",".join(BASELINES),
        help=f"the policies shown beside them, comma-separated, or 'none' (default: {','.join(BASELINES)})",
    )
    evaluate.add_argument(
        "--split", choices=("test", "validation"), default="test", help="the cases and their seed (default: test)"
    )
    evaluate.add_argument(
        "--sizes",
        help="instead of the split's cases: random swarms of these sizes (comma-separated), at --speed, "
        "from the split's seed",
    )
    evaluate.add_argument("--speed", type=float, default=4.0, help="their maximum speed, m/s (default 4)")
    evaluate.add_argument("--plot", type=Path, help="also draw success and collisions against N (PNG)")
    evaluate.add_argument("--json", type=Path, help="also write the rows here")
    evaluate.add_argument("--episodes", type=int, default=100, help="episodes per row (default 100)")
    evaluate.add_argument("--only", help="rows whose scenario name contains this (e.g. 'training' or 'N=3')")
    evaluate.set_defaults(func=_eval)
    recording_cli.add_commands(sub)
    demo = sub.add_parser("demo", help="start a vehicle and fly it with a scripted client")
    demo.add_argument("--persona", choices=("px4", "ardupilot"), default="px4")
    demo.set_defaults(func=_demo)
    return parser


def _check(args: argparse.Namespace) -> int:
    from contracts.errors import ConfigError
    from harness.scenarios.bundled import resolve

    try:
        s, _ = resolve(args.scenario)
    except ConfigError as exc:
        print(exc, file=sys.stderr)
        return 2
    events = ", ".join(e.action for e in s.timeline) or "none"
    print(
        f"{s.name}: {len(s.vehicles)} vehicles, {s.agents.max_speed:g} m/s, {s.agents.policy}, "
        f"{s.clock}, {s.duration_s:g} s, goal radius {s.goal_radius_m:g} m, events: {events}"
    )
    return 0


def _run(args: argparse.Namespace) -> int:
    from harness.run.command import run_command

    return run_command(
        args.scenario,
        seed=args.seed,
        out=args.out,
        summary=args.summary,
        realtime=args.realtime,
        duration_s=args.duration,
        group_size=args.group,
        cores=args.cores,
        quiet=args.quiet,
        hosts=args.hosts,
        firmware=firmware_binaries(args, os.environ),
    )


def _worker(args: argparse.Namespace) -> int:
    from harness.run.worker import main as worker_main

    return worker_main(["--hosts", str(args.hosts), "--name", args.name, "--logs", str(args.logs)])


def _train(args: argparse.Namespace) -> int:
    from agents.learning.train import Trainer
    from agents.learning.train_config import TrainConfig
    from contracts.errors import ConfigError

    given = (("seed", args.seed), ("name", args.name), ("out_dir", args.out_dir))
    overrides = {k: v for k, v in given if v is not None}
    try:
        config = TrainConfig.from_toml(args.config, **overrides) if args.config else TrainConfig(**overrides)
    except (ConfigError, TypeError, ValueError) as exc:
        print(f"swarm train: {exc}", file=sys.stderr)
        return 2
    policy = Trainer(config, resume=args.resume, progress_bar=not args.no_progress).run()
    print(f"policy: {policy}")
    return 0


def _run_options(parser: argparse.ArgumentParser, config: str, out_dir: str) -> None:
    """The options of a training run: its config file, and what the command line overrides."""
    parser.add_argument("config", nargs="?", type=Path, help=f"a TOML file setting {config}")
    parser.add_argument("--seed", type=int, help="override the config's seed")
    parser.add_argument("--name", help="override the run name (output folder <out-dir>/<name>)")
    parser.add_argument("--out-dir", help=f"override the output root (default {out_dir})")
    parser.add_argument("--resume", action="store_true", help="continue from <out>/checkpoint.pt")


def _imitate(args: argparse.Namespace) -> int:
    from agents.learning.imitation import Imitation, ImitationConfig
    from contracts.errors import ConfigError

    given = (("seed", args.seed), ("name", args.name), ("out_dir", args.out_dir))
    overrides = {k: v for k, v in given if v is not None}
    try:
        config = ImitationConfig.from_toml(args.config, **overrides) if args.config else ImitationConfig(**overrides)
        imitation = Imitation(config, resume=args.resume)
    except (ConfigError, TypeError) as exc:
        print(f"swarm imitate: {exc}", file=sys.stderr)
        return 2
    print(f"policy: {imitation.run()}")
    return 0


def _eval(args: argparse.Namespace) -> int:
    import dataclasses
    import json

    from agents.learning.evaluate import (
        POLICY_WIDTH,
        evaluate,
        format_table,
        policy_act,
        random_case,
        table_head,
        with_bare_networks,
    )
    from agents.policies import DEFAULT
    from contracts.errors import ConfigError
    from harness.scenarios.evaluation import split

    if args.episodes < 1:
        print("swarm eval: --episodes must be at least 1", file=sys.stderr)
        return 2
    chosen = split(args.split, args.episodes)
    if args.sizes:
        try:
            sizes = [int(n) for n in args.sizes.split(",")]
            if min(sizes) < 1 or not args.speed > 0:
                raise ValueError
        except ValueError:
            print("swarm eval: --sizes takes swarm sizes >= 1 (e.g. 3,6,10), --speed a speed > 0", file=sys.stderr)
            return 2
        chosen = dataclasses.replace(chosen, cases=tuple(random_case(n, args.speed, args.episodes) for n in sizes))
    cases = tuple(c for c in chosen.cases if args.only is None or args.only in c.name)
    if not cases:
        print(f"swarm eval: no scenario matches {args.only!r}", file=sys.stderr)
        return 2
    baselines = [] if args.baselines == "none" else [b for b in args.baselines.split(",") if b]
    names = list(dict.fromkeys([*(args.policy or [DEFAULT]), *baselines]))
    try:
        acts = with_bare_networks({name: policy_act(name) for name in names})
    except ConfigError as exc:
        print(f"swarm eval: {exc}", file=sys.stderr)
        return 2
    print(f"split: {chosen.name} (seed {chosen.seed}); policies: {', '.join(names)}")
    width = max([POLICY_WIDTH, *map(len, acts)])
    print(table_head(width), file=sys.stderr)
    rows = evaluate(
        acts,
        dataclasses.replace(chosen, cases=cases),
        progress=lambda r: print(format_table([r], width).splitlines()[-1], file=sys.stderr, flush=True),
    )
    print(format_table(rows, width))
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))
    if args.plot:
        from agents.learning.plots import plot_scaling

        plot_scaling(rows, args.plot, f"{chosen.name} split, {args.episodes} episodes a point")
    return 0


def _vehicle(args: argparse.Namespace) -> int:
    from contracts.errors import ConfigError
    from vehicles import cli as vehicle_cli
    from vehicles.config import VehicleProcessConfig

    try:
        config = VehicleProcessConfig.from_namespace(args)
    except ConfigError as exc:
        print(f"swarm vehicle: {exc}", file=sys.stderr)
        return 2
    return vehicle_cli.run(config)


def _demo(args: argparse.Namespace) -> int:
    from harness.ground.demo import fly_demo

    return fly_demo(args.persona)


def main(argv: list[str] | None = None) -> int:
    from contracts.argv import parse_args

    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["vehicle"]:
        from vehicles import cli as vehicle_cli

        if vehicle_cli.split_backend(argv[1:])[0] != vehicle_cli.BACKENDS[0]:  # another backend: its own options
            return vehicle_cli.main(argv[1:])
    args = parse_args(build_parser(), argv)
    return args.func(args)
