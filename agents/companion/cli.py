"""Command line of the agent process: ``python -m agents --id N --bus ENDPOINT ...`` (``AgentProcessConfig``)."""

from __future__ import annotations

import dataclasses
import signal
import sys
from pathlib import Path

from agents.companion.config import AgentConfig, AgentProcessConfig
from contracts.argv import parse_args
from contracts.errors import ConfigError, HarnessError
from vehicles.cli import one_blas_thread


def from_scenario(path: Path, given: AgentConfig) -> AgentConfig:
    """Agent ``given.id`` of the scenario at ``path``, talking where ``given`` says."""
    from agents.companion.config import agent_config
    from agents.scenario import load_scenario

    scenario = load_scenario(path)
    if not 0 <= given.id < len(scenario.vehicles):
        raise ConfigError(f"{path}: --id {given.id}, the scenario has vehicles 0..{len(scenario.vehicles) - 1}")
    config = agent_config(
        scenario,
        given.id,
        scenario.agents.policy,
        bus=given.bus,
        run=given.run,
        realtime=True,
        epoch_ns=given.epoch_ns,
        listen=given.listen,
    )
    if given.mavlink is not None:
        config = dataclasses.replace(config, mavlink=given.mavlink, vehicle_system_id=given.vehicle_system_id)
    if config.mavlink is None:
        raise ConfigError(f"{path}: vehicles[{given.id}] names no autopilot (mavlink = URL): give --mavlink")
    return config


def main(argv: list[str] | None = None) -> int:
    one_blas_thread()
    from agents.companion.process import AgentHost
    from contracts.observation import warm_up

    warm_up()  # the compiled observation, loaded before the first tick rather than during it

    parser = AgentProcessConfig.parser()
    parser.description = "The companion computer of vehicle N."
    try:
        args = parse_args(parser, argv)
        args.realtime = args.realtime or args.scenario is not None  # the field setup is on the wall clock
        config = AgentProcessConfig.from_namespace(args)
        if config.exit_with_parent:
            from contracts.lifecycle import exit_with_parent

            exit_with_parent()
        members = list(config.members()) if config.scenario is None else [from_scenario(config.scenario, config.agent)]
        node = AgentHost(members)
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
