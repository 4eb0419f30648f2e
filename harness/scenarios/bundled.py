"""The scenarios shipped with the package (``harness/scenarios/*.toml``), by name."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from agents.scenario import Scenario, load_scenario, parse_scenario
from contracts.errors import ConfigError

DEMO = "high_speed"
"""The bundled scenario ``swarm run`` flies when given none (``bundled("demo")``)."""


def bundled_names() -> list[str]:
    """Names of the scenarios shipped with the package."""
    return sorted(p.name[:-5] for p in resources.files("harness.scenarios").iterdir() if p.name.endswith(".toml"))


def bundled(name: str) -> Scenario:
    """A scenario shipped with the package, by name; ``demo`` names ``DEMO``."""
    name = DEMO if name == "demo" else name
    if name not in bundled_names():
        raise ConfigError(f"no bundled scenario {name!r}; there are: {', '.join(bundled_names())}")
    ref = resources.files("harness.scenarios") / f"{name}.toml"
    return parse_scenario(ref.read_text(), f"{name}.toml (bundled)")


def resolve(name_or_path: str) -> tuple[Scenario, str]:
    """A bundled scenario by name, or a scenario file; with the file's text (for the recording)."""
    if name_or_path == "demo" or name_or_path in bundled_names():
        name = DEMO if name_or_path == "demo" else name_or_path
        return bundled(name), (resources.files("harness.scenarios") / f"{name}.toml").read_text()
    scenario = load_scenario(name_or_path)
    return scenario, Path(name_or_path).read_text()
