"""Command line of the agent process: ``python -m agents --id N --bus ENDPOINT ...`` (``AgentProcessConfig``)."""

from __future__ import annotations

import signal
import sys

from agents.config import AgentProcessConfig
from contracts.argv import parse_args
from contracts.errors import ConfigError, HarnessError
from vehicles.cli import one_blas_thread


def main(argv: list[str] | None = None) -> int:
    one_blas_thread()
    from agents.process import AgentHost
    from contracts.observation import warm_up

    warm_up()  # the compiled observation, loaded before the first tick rather than during it

    parser = AgentProcessConfig.parser()
    parser.description = "The companion computer of vehicle N."
    try:
        config = AgentProcessConfig.from_namespace(parse_args(parser, argv))
        if config.exit_with_parent:
            from contracts.lifecycle import exit_with_parent

            exit_with_parent()
        node = AgentHost(list(config.members()))
    except (ConfigError, ValueError, OSError, HarnessError) as exc:
        print(f"agent: {exc}", file=sys.stderr)
        return 2
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: node.stop())
    try:
        node.run()
    except HarnessError as exc:
        print(exc, file=sys.stderr)
        return 1
    return 0
