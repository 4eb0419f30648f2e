"""What ``swarm train`` leaves behind besides the actor: metrics (CSV and TensorBoard), the
progress bar, checkpoints to resume from, and the provenance of the run."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path
from typing import Any, Protocol

import torch

from agents.learning.replay import ReplayBuffer


class ProgressBar(Protocol):
    """What the loop asks of a progress bar (tqdm's, or none)."""

    def update(self, n: int) -> object: ...

    def set_postfix(self, **kw: Any) -> object: ...

    def close(self) -> object: ...


Stateful = torch.nn.Module | torch.optim.Optimizer
"""What a checkpoint keeps the ``state_dict`` of: networks and their optimizers."""


def provenance() -> dict:
    """How a run is made, for its actors' specs: the command line, the software version and, in
    a git checkout, the commit (with ``+changes`` when tracked files differ from it)."""
    from contracts import __version__

    out = {"command": " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]), "software_version": __version__}
    root = Path(__file__).resolve().parents[1]
    try:
        commit = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()
        out["git_commit"] = commit + ("+changes" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        pass
    return out


class MetricsLog:
    """metrics.csv (one row per evaluation) and TensorBoard, when it is installed."""

    def __init__(self, out: Path) -> None:
        self.path = out / "metrics.csv"
        self.tb = None
        try:
            from torch.utils.tensorboard import SummaryWriter

            self.tb = SummaryWriter(str(out / "tb"))
        except ImportError:
            pass

    def write(self, history: list[dict]) -> None:
        """Rewrite the CSV from every row so far (later rows may add columns); the last row to
        TensorBoard."""
        rows = [{k: ("" if v is None else v) for k, v in r.items()} for r in history]
        keys = list(dict.fromkeys(k for r in rows for k in r))
        with self.path.open("w", newline="") as f:
            w = csv.DictWriter(f, keys)
            w.writeheader()
            w.writerows(rows)
        row = history[-1]
        if self.tb is not None:
            step = int(row["charts/transitions"])
            for k, v in row.items():
                if isinstance(v, (int, float)) and k != "charts/transitions":
                    self.tb.add_scalar(k, v, step)

    def close(self) -> None:
        if self.tb is not None:
            self.tb.close()


def open_bar(total: int, done: int, enabled: bool) -> ProgressBar:
    try:
        from tqdm import tqdm
    except ImportError:
        enabled = False
    if not enabled:
        return _NoBar()
    return tqdm(total=total, initial=done, unit="tr", unit_scale=True, dynamic_ncols=True)


class _NoBar:
    def update(self, n: int) -> None:
        pass

    def set_postfix(self, **kw: object) -> None:
        pass

    def close(self) -> None:
        pass


def save_checkpoint(out: Path, modules: dict[str, Stateful], progress: dict, rngs: dict, buffer: ReplayBuffer) -> None:
    """``out/checkpoint.pt`` (weights, progress, generator states) and ``out/replay.npz``; the
    checkpoint is replaced last and atomically, so a run killed while saving resumes from the
    previous one."""
    state: dict = {k: m.state_dict() for k, m in modules.items()}
    state["progress"], state["rng"] = progress, rngs
    tmp = out / "checkpoint.pt.tmp"
    torch.save(state, tmp)
    buffer.save(out / "replay.npz")
    tmp.replace(out / "checkpoint.pt")


def load_checkpoint(out: Path, modules: dict[str, Stateful], buffer: ReplayBuffer) -> tuple[dict, dict]:
    """Restore the weights into ``modules`` and the buffer from ``out``; returns the progress and
    the generator states that ``save_checkpoint`` stored."""
    state = torch.load(out / "checkpoint.pt", weights_only=False)
    for k, m in modules.items():
        m.load_state_dict(state[k])
    buffer.load(out / "replay.npz")
    return state["progress"], state["rng"]
