"""Nothing on the recorded path calls math whose last bit depends on the CPU: no BLAS (``@``,
``dot``, ``linalg``, scipy), no libm or numpy transcendental, no numpy normal draws. A static
check of the source, so it holds on any machine (docs/architecture.md, "Bits that do not depend
on the CPU"); ``contracts.portable`` and ``agents.mlp`` are what to call instead."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
RECORDED = sorted(
    [p for p in (ROOT / "contracts").glob("*.py") if p.name != "portable.py"]
    + [p for p in (ROOT / "vehicles").glob("*.py") if p.name != "tuning.py"]
    + [ROOT / "agents" / n for n in ("policy.py", "mlp.py", "companion.py", "process.py", "task.py", "env.py")]
    + [ROOT / "harness" / n for n in ("run.py", "score.py", "foxglove.py", "recorder.py", "scenario.py",
                                       "launch.py")])
"""Every module a vehicle, an agent or the recorder runs between an input and what is recorded.
Left out, each for its reason: ``contracts/portable.py`` is the replacement itself;
``vehicles/tuning.py`` derives gains offline and only decides whether a ground station's gain
change is stable (a yes or no, with margins to spare); in ``agents/env.py`` only the compiled
observation is on the path, and its training-only code is allowed below."""
TRANSCENDENTAL = {"sin", "cos", "tan", "arcsin", "arccos", "arctan", "arctan2", "asin", "acos", "atan", "atan2",
                  "sinh", "cosh", "tanh", "exp", "exp2", "expm1", "log", "log2", "log10", "log1p", "power", "pow",
                  "hypot", "cbrt", "erf", "gamma", "lgamma", "fsum", "dist"}
BLAS = {"dot", "matmul", "vdot", "inner", "outer", "einsum", "tensordot", "linalg"}
TRAINING_ONLY = {("env.py", "SwarmNavigation"), ("env.py", "_separated")}
"""The environment's own classes and helpers, which no process runs (training and eval only)."""


def _violations(path: Path) -> list[str]:
    tree = ast.parse(path.read_text())
    out = []
    skip = {id(n) for node in ast.walk(tree) if isinstance(node, (ast.ClassDef, ast.FunctionDef))
            and (path.name, node.name) in TRAINING_ONLY for n in ast.walk(node)}
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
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
def test_no_cpu_dependent_math_on_the_recorded_path(path):
    assert _violations(path) == []


def test_the_check_finds_what_it_looks_for(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("import math\nimport numpy as np\nfrom scipy.linalg import expm\n"
                   "def f(x, w, g):\n    return np.tanh(x @ w) + math.sin(1.0) + np.linalg.norm(x) + "
                   "g.standard_normal(3)\n")
    found = _violations(bad)
    assert len(found) == 6 and any("scipy" in v for v in found) and any("@" in v for v in found)
