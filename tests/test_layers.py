"""The house the right way up: ``contracts`` at the bottom, then ``vehicles``, ``agents`` and
``harness`` on top. Imports only go down (or stay within a package), and no two modules import
each other, directly or round a longer circle. Inside a floor the rooms (its subpackages) are
layers too: each imports only the rooms ``ROOMS`` allows it. Every import counts: at module
level, inside a function and under ``TYPE_CHECKING``, since each is a dependency a reader has to
follow."""

from __future__ import annotations

import ast
import subprocess
import sys

import pytest

from tests.import_graph import GRAPH, LAYERS, MODULES, ROOMS, ROOT, reachable, room_of


def test_every_import_goes_down_the_layers_or_stays_in_its_package() -> None:
    upward = [
        f"{m} imports {d}"
        for m, deps in sorted(GRAPH.items())
        for d in sorted(deps)
        if LAYERS.index(d.split(".")[0]) > LAYERS.index(m.split(".")[0])
    ]
    assert not upward, "\n".join(upward)


def _cycle() -> list[str] | None:
    """One circle of imports between modules (a package's ``__init__`` aside), or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        stack.append(m)
        for d in sorted(GRAPH[m]):
            if d in LAYERS:  # importing a package's __init__ is not a circle through its modules
                continue
            if state.get(d) == 1:
                return stack[stack.index(d) :] + [d]
            if d not in state and (found := visit(d)):
                return found
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(GRAPH):
        if m not in state and (found := visit(m)):
            return found
    return None


def test_no_two_modules_import_each_other_round_any_circle() -> None:
    circle = _cycle()
    assert circle is None, " -> ".join(circle)


def test_the_check_sees_a_back_edge_and_a_circle(monkeypatch: pytest.MonkeyPatch) -> None:
    """The checks themselves can fail: a vehicle importing the launcher, and a circle."""
    monkeypatch.setitem(GRAPH, "vehicles.mavlink.link", GRAPH["vehicles.mavlink.link"] | {"harness.run.execute"})
    try:
        test_every_import_goes_down_the_layers_or_stays_in_its_package()
    except AssertionError as exc:
        assert "vehicles.mavlink.link imports harness.run.execute" in str(exc)
    else:
        raise AssertionError("a back-edge went unseen")
    monkeypatch.setitem(GRAPH, "contracts.units", GRAPH["contracts.units"] | {"contracts.bus"})
    monkeypatch.setitem(GRAPH, "contracts.bus", GRAPH["contracts.bus"] | {"contracts.units"})
    assert _cycle() is not None


def test_the_bottom_package_needs_nothing_of_the_project_to_import() -> None:
    """``contracts`` imports in a fresh interpreter without loading any other project package."""
    code = (
        "import sys, contracts.bus, contracts.messages, contracts.observation, contracts.lifecycle, "
        "contracts.units, contracts.errors, contracts.portable; "
        "print(sorted({m.split('.')[0] for m in sys.modules} & {'vehicles', 'agents', 'harness'}))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.strip() == "[]"


def _room_breaches() -> list[str]:
    """Imports from one room into another of the same floor that ``ROOMS`` does not allow."""
    breaches = []
    for m, deps in sorted(GRAPH.items()):
        for d in sorted(deps):
            here, there = room_of(m), room_of(d)
            same_floor = here.split(".")[0] == there.split(".")[0]
            if same_floor and there != here and there not in ROOMS[here] and d not in LAYERS:
                breaches.append(f"{m} ({here}) imports {d} ({there})")
    return breaches


def test_every_import_between_rooms_of_a_floor_is_one_the_rooms_allow() -> None:
    breaches = _room_breaches()
    assert not breaches, "\n".join(breaches)


def test_every_subpackage_is_a_room() -> None:
    """A new subpackage says where it stands: a module outside any declared room fails here."""
    packages = {m for m, p in MODULES.items() if p.name == "__init__.py"}
    assert packages - ROOMS.keys() == set()


def test_the_room_check_sees_a_breach(monkeypatch: pytest.MonkeyPatch) -> None:
    """The dynamics import nothing else of the vehicles; the companion never imports the learning."""
    monkeypatch.setitem(GRAPH, "vehicles.dynamics.plant", GRAPH["vehicles.dynamics.plant"] | {"vehicles.mavlink.link"})
    monkeypatch.setitem(
        GRAPH, "agents.companion.process", GRAPH["agents.companion.process"] | {"agents.learning.train"}
    )
    assert _room_breaches() == [
        "agents.companion.process (agents.companion) imports agents.learning.train (agents.learning)",
        "vehicles.dynamics.plant (vehicles.dynamics) imports vehicles.mavlink.link (vehicles.mavlink)",
    ]


def test_nothing_the_agent_process_imports_imports_torch() -> None:
    """The agent process runs its policy with numpy: no module it reaches names torch (which
    would load a large library into every agent, and BLAS onto the recorded path)."""
    torch_users = sorted(
        m
        for m in reachable("agents.__main__")
        if any(isinstance(n, ast.Import | ast.ImportFrom) and _names_torch(n) for n in ast.walk(_parse(m)))
    )
    assert torch_users == []


def test_the_agent_process_loads_no_torch() -> None:
    """The same, as Python sees it: the agent's entry point and its process loaded, torch is not."""
    code = (
        "import sys, agents.companion.process, agents.companion.cli; "
        "print(sorted(m for m in sys.modules if m == 'torch' or m.startswith('torch.')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.strip() == "[]"


def _parse(module: str) -> ast.Module:
    path = MODULES[module]
    return ast.parse(path.read_text(), str(path))


def _names_torch(node: ast.Import | ast.ImportFrom) -> bool:
    names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""]
    return any(n == "torch" or n.startswith("torch.") for n in names)
