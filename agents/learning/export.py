"""Export the trained actor to the small file the agent processes run with numpy.

The file is a ``.npz``: ``spec`` (a JSON string: format, observation layout and scaling,
activations, how the training was configured) and the weights ``w0, b0, w1, b1, ...`` (float32,
``w`` as (in, out)). ``agents.policies.policy.ActorPolicy`` reads it without importing torch.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from torch import nn

from agents.policies.baselines import OrcaShield
from agents.policies.policy import FORMAT, VERSION
from contracts.observation import HORIZON_S, NEAR_M, SPEED_REF_MPS, observation_layout

OFFSET_SCALE_M = 50.0
"""Neighbour offsets are divided by this (the training environment's observation range)."""


def actor_spec(
    neighbours: int = 2, trained: dict | None = None, shield: OrcaShield | None = None, paced: bool = False
) -> dict:
    """The spec of an exported actor; ``shield``: the filter it flies behind (none if None);
    ``paced``: it observes the paced layout (``contracts.observation.PACE_FEATURE`` per slot)."""
    spec = {
        "format": FORMAT,
        "version": VERSION,
        "observation": {
            "layout": list(observation_layout(neighbours, paced)),
            "neighbours": neighbours,
            "paced": paced,
            "target_far": "direction x min(distance / (max_speed x horizon_s), 1)",
            "near": "direction x min(distance / near_m, 1)",
            "pace": "own distance to go / max(own, the neighbour's); 0 in an empty slot (paced layout)",
            "horizon_s": HORIZON_S,
            "near_m": NEAR_M,
            "velocity": "m/s / max_speed",
            "max_speed": "m/s / speed_ref_mps",
            "speed_ref_mps": SPEED_REF_MPS,
            "offset_scale_m": OFFSET_SCALE_M,
        },
        "hidden_activation": "relu",
        "output_activation": "tanh",
        "action": "north/east velocity reference = output x max_speed",
        "trained": trained or {},
    }
    if shield is not None:
        spec["shield"] = shield.as_spec()
    return spec


def export_actor(
    actor: nn.Module,
    path: Path,
    neighbours: int = 2,
    trained: dict | None = None,
    shield: OrcaShield | None = None,
    paced: bool = False,
) -> None:
    """Write ``actor`` (Linear layers with ReLU between and tanh after the last) to ``path``."""
    linears = [m for m in actor.modules() if isinstance(m, nn.Linear)]
    arrays: dict[str, Any] = {}
    for i, layer in enumerate(linears):
        arrays[f"w{i}"] = layer.weight.detach().numpy().T.astype(np.float32)
        arrays[f"b{i}"] = layer.bias.detach().numpy().astype(np.float32)
    spec = json.dumps(actor_spec(neighbours, trained, shield, paced), sort_keys=True, default=str)
    tmp = Path(path).with_suffix(".tmp.npz")
    np.savez(tmp, spec=np.array(spec), **arrays)
    tmp.replace(path)
