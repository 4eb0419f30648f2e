"""The policies an agent flies, which the companion and the learning both use: the built-in
controllers and the exported actor (``policy``), its compiled forward pass (``mlp``), the classic
baselines (``baselines``), and the bundled trained actor. No torch.

This module holds their names: trained actors shipped with the package (``policy =
"bundled:NAME"`` in a scenario) and the built-in controllers (``policy = "builtin:NAME"``).

``navigation.npz`` is the actor that ``swarm imitate --seed 1`` makes with the default config:
paced ORCA imitated by DAgger over swarms of 3 to 50, flying behind ORCA's shield (its spec's
``shield``), picked on the validation split. It is regenerated, never edited, by the commands in
docs/results.md ("How the bundled policy is made"): the run, then copying its ``policy.npz``
here. Its spec records the command, the seed, the commit and the validation figures.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

PREFIX = "bundled:"
BUILTIN_PREFIX = "builtin:"
PACE = "builtin:pace"
"""The hand-written controller (``agents.policies.policy.PacePolicy``): straight at the target, at a speed
from which it can still stop there."""
ORCA = "builtin:orca"
"""Optimal reciprocal collision avoidance (``agents.policies.baselines.OrcaPolicy``, RVO2): straight at the
target, changed as little as needed to keep clear of the neighbours it observes."""
PACED_ORCA = "builtin:paced-orca"
"""ORCA for this task's vehicles (``agents.policies.baselines.PacedOrcaPolicy``): pace's velocity made
collision-free, with a radius that grows with the speed by the vehicles' lag."""
STRAIGHT = "builtin:straight"
"""Straight at the target at full speed, avoiding no one (``agents.policies.baselines.StraightPolicy``): the
lower bound."""
BUILTINS = (PACE, ORCA, PACED_ORCA, STRAIGHT)
BASELINES = (ORCA, PACE, STRAIGHT)
"""The classic policies every ``swarm eval`` table shows beside the policy it evaluates."""
DEFAULT = "bundled:navigation"
"""What agents fly when a scenario or the agent's command line names no policy. A missing file
is an error where the policy is loaded (``agents.policies.policy.policy_file``), never a fallback."""


def names() -> list[str]:
    return sorted(p.name.removesuffix(".npz") for p in resources.files(__name__).iterdir() if p.name.endswith(".npz"))


def path(spec: str) -> Path | None:
    """The file of a ``bundled:NAME`` spec, or None when there is no such bundled policy."""
    name = spec.removeprefix(PREFIX)
    p = Path(str(resources.files(__name__) / f"{name}.npz"))
    return p if p.is_file() else None
