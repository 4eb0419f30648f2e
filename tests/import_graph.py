"""The project's import graph, read from the source (every import: module level, in functions,
under ``TYPE_CHECKING``): for the layering test and to find the recorded path's modules."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LAYERS = ("contracts", "vehicles", "agents", "harness")
"""Bottom first: a package may import those before it, never those after it."""


def _module_of(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> set[str]:
    """The project modules ``path`` imports (``from a import b`` counts ``a.b`` where that is a module)."""
    package = _module_of(path) if path.name == "__init__.py" else _module_of(path).rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1] + [base]).strip(".")
            modules = {f"{base}.{a.name}" for a in node.names} & MODULES.keys()
            found |= modules or {base}  # ``from a import b``: the module a.b, else a's own names
    return {m for m in found if m.split(".")[0] in LAYERS and m in MODULES}


MODULES = {_module_of(p): p for layer in LAYERS for p in (ROOT / layer).rglob("*.py")}
GRAPH = {m: _imports(p) - {m} for m, p in MODULES.items()}


def reachable(*roots: str) -> set[str]:
    """The modules ``roots`` import, directly or through others (packages' ``__init__`` aside)."""
    seen: set[str] = set()
    todo = list(roots)
    while todo:
        m = todo.pop()
        if m not in seen:
            seen.add(m)
            todo += [d for d in GRAPH[m] if d not in LAYERS]
    return seen


ROOMS: dict[str, set[str]] = {
    "vehicles.dynamics": set(),
    "vehicles.mavlink": set(),
    "vehicles.autopilot": {"vehicles.dynamics", "vehicles.mavlink"},
    "vehicles.firmware_physics": {"vehicles.dynamics"},
    "vehicles": {"vehicles.dynamics", "vehicles.mavlink", "vehicles.autopilot", "vehicles.firmware_physics"},
    "agents.policies": set(),
    "agents.scenario": {"agents.policies"},
    "agents.companion": {"agents.policies", "agents.scenario"},
    "agents.learning": {"agents.policies", "agents.scenario", "agents.companion"},
    "agents": {"agents.policies", "agents.scenario", "agents.companion", "agents.learning"},
    "harness.scenarios": set(),
    "harness.recording": set(),
    "harness.run": {"harness.scenarios", "harness.recording"},
    "harness.ground": {"harness.run"},
    "harness.cli": {"harness.scenarios", "harness.recording", "harness.run", "harness.ground"},
    "harness": set(),
    "contracts": set(),
}
"""The rooms of each floor (its subpackages; the floor itself holds its process's own modules)
and the rooms of the same floor each may import. Rooms of the floors below are always allowed."""


def room_of(module: str) -> str:
    """The room a module is in: the longest room name it starts with."""
    parts = module.split(".")
    for n in range(len(parts), 0, -1):
        if ".".join(parts[:n]) in ROOMS:
            return ".".join(parts[:n])
    raise KeyError(module)
