"""The house the right way up: ``contracts`` at the bottom, then ``vehicles``, ``agents`` and
``harness`` on top. Imports only go down (or stay within a package), and no two modules import
each other, directly or round a longer circle. Every import counts: at module level, inside a
function and under ``TYPE_CHECKING``, since each is a dependency a reader has to follow."""

from __future__ import annotations

from tests.import_graph import GRAPH, LAYERS, ROOT


def test_every_import_goes_down_the_layers_or_stays_in_its_package():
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


def test_no_two_modules_import_each_other_round_any_circle():
    circle = _cycle()
    assert circle is None, " -> ".join(circle)


def test_the_check_sees_a_back_edge_and_a_circle(monkeypatch):
    """The checks themselves can fail: a vehicle importing the launcher, and a circle."""
    monkeypatch.setitem(GRAPH, "vehicles.mavlink.link", GRAPH["vehicles.mavlink.link"] | {"harness.run.execute"})
    try:
        test_every_import_goes_down_the_layers_or_stays_in_its_package()
    except AssertionError as exc:
        assert "vehicles.link imports harness.run" in str(exc)
    else:
        raise AssertionError("a back-edge went unseen")
    monkeypatch.setitem(GRAPH, "contracts.units", GRAPH["contracts.units"] | {"contracts.bus"})
    monkeypatch.setitem(GRAPH, "contracts.bus", GRAPH["contracts.bus"] | {"contracts.units"})
    assert _cycle() is not None


def test_the_bottom_package_needs_nothing_of_the_project_to_import():
    """``contracts`` imports in a fresh interpreter without loading any other project package."""
    import subprocess
    import sys

    code = (
        "import sys, contracts.bus, contracts.messages, contracts.observation, contracts.lifecycle, "
        "contracts.units, contracts.errors, contracts.portable; "
        "print(sorted({m.split('.')[0] for m in sys.modules} & {'vehicles', 'agents', 'harness'}))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.strip() == "[]"
