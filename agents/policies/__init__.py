"""Trained actors shipped with the package (``policy = "bundled:NAME"`` in a scenario).

``navigation.npz`` is the paper's task trained on 3 agents; it is regenerated, never edited, by
the command in docs/results.md (``swarm train`` with the default config and seed, then copying
its ``policy.npz`` here).
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

PREFIX = "bundled:"
DEFAULT = "bundled:navigation"
"""What agents fly when a scenario names no policy, once the file is here."""


def names() -> list[str]:
    return sorted(p.name.removesuffix(".npz") for p in resources.files(__name__).iterdir()
                  if p.name.endswith(".npz"))


def path(spec: str) -> Path | None:
    """The file of a ``bundled:NAME`` spec, or None when there is no such bundled policy."""
    name = spec.removeprefix(PREFIX)
    p = Path(str(resources.files(__name__) / f"{name}.npz"))
    return p if p.is_file() else None


def default_policy() -> str:
    """The bundled actor when it ships, else the built-in pace controller."""
    return DEFAULT if path(DEFAULT) is not None else "builtin:pace"
