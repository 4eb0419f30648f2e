"""Scenario files: what a run is (the environment, the vehicles, the agents, a timeline of events
and faults, the success criterion, the duration, the seed and the clock), validated completely
before anything starts.

- ``model``: the frozen dataclasses the harness and the agents read (``Scenario`` and its parts);
- ``fields``: the typed field readers that collect every problem with its line;
- ``fleets``: the vehicle entries, or a fleet from a count and layouts (``formation``);
- ``timeline``: events and faults;
- ``validation``: a whole file (``load_scenario``, ``parse_scenario``).
"""

from agents.scenario.fleets import formation, random_layout
from agents.scenario.model import (
    AgentSpec,
    Environment,
    Fault,
    Problem,
    Safety,
    Scenario,
    ScenarioError,
    TimelineEvent,
    VehicleSpec,
)
from agents.scenario.validation import load_scenario, parse_scenario

__all__ = [
    "AgentSpec",
    "Environment",
    "Fault",
    "Problem",
    "Safety",
    "Scenario",
    "ScenarioError",
    "TimelineEvent",
    "VehicleSpec",
    "formation",
    "load_scenario",
    "parse_scenario",
    "random_layout",
]
