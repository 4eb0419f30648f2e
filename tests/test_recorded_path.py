"""Nothing on the recorded path calls math whose last bit depends on the CPU: no BLAS (``@``,
``dot``, ``linalg``, scipy), no libm or numpy transcendental, no numpy normal draws. A static
check of the source, so it holds on any machine (docs/architecture.md, "Bits that do not depend
on the CPU"); ``contracts.portable`` and ``agents.policies.mlp`` are what to call instead."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from tests.import_graph import MODULES, reachable

PROCESSES = ("vehicles.__main__", "agents.__main__", "harness.recording.recorder", "harness.run.execute")
"""What runs between an input and what is recorded: the vehicle, agent and recorder processes, and
the harness's clock and scoring."""
EXEMPT = {"contracts.portable", "vehicles.dynamics.tuning"}
"""``contracts.portable`` is the replacement itself; ``vehicles.dynamics.tuning`` derives gains offline and
only decides whether a ground station's gain change is stable (a yes or no, with margins to spare)."""
RECORDED = sorted(MODULES[m] for m in reachable(*PROCESSES) - EXEMPT)
"""Every module those import, found from the source, so a new one cannot be left out."""
TRANSCENDENTAL = {
    "sin",
    "cos",
    "tan",
    "arcsin",
    "arccos",
    "arctan",
    "arctan2",
    "asin",
    "acos",
    "atan",
    "atan2",
    "sinh",
    "cosh",
    "tanh",
    "exp",
    "exp2",
    "expm1",
    "log",
    "log2",
    "log10",
    "log1p",
    "power",
    "pow",
    "hypot",
    "cbrt",
    "erf",
    "gamma",
    "lgamma",
    "fsum",
    "dist",
}
BLAS = {"dot", "matmul", "vdot", "inner", "outer", "einsum", "tensordot", "linalg"}


def _violations(path: Path) -> list[str]:
    tree = ast.parse(path.read_text())
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.BinOp) and isinstance(node.op, ast.MatMult):
            out.append(f"{path.name}:{node.lineno}: @ (BLAS)")
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name):
            module, name = node.value.id, node.attr
            if module in ("np", "numpy", "math") and name in TRANSCENDENTAL:
                out.append(f"{path.name}:{node.lineno}: {module}.{name}")
            if module in ("np", "numpy") and name in BLAS:
                out.append(f"{path.name}:{node.lineno}: {module}.{name} (BLAS)")
            if name in ("standard_normal", "normal") and module not in ("portable",):
                out.append(f"{path.name}:{node.lineno}: .{name} (numpy's ziggurat calls libm)")
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            names = [a.name for a in node.names] + ([node.module] if isinstance(node, ast.ImportFrom) else [])
            if any(n and n.split(".")[0] == "scipy" for n in names):
                out.append(f"{path.name}:{node.lineno}: scipy")
    return out


@pytest.mark.parametrize("path", RECORDED, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_no_cpu_dependent_math_on_the_recorded_path(path: Path) -> None:

    assert _violations(path) == []


def test_the_check_finds_what_it_looks_for(tmp_path: Path) -> None:
    bad = tmp_path / "bad.py"
    bad.write_text(
        "import math\nimport numpy as np\nfrom scipy.linalg import expm\n"
        "def f(x, w, g):\n    return np.tanh(x @ w) + math.sin(1.0) + np.linalg.norm(x) + "
        "g.standard_normal(3)\n"
    )
    found = _violations(bad)
    assert len(found) == 6 and any("scipy" in v for v in found) and any("@" in v for v in found)
