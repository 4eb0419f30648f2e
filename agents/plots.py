"""The training curve: evaluation success and episode return over transitions, stages shaded."""

from __future__ import annotations

import csv
from pathlib import Path


def read_metrics(path: Path) -> list[dict[str, float]]:
    with Path(path).open() as f:
        return [{k: float(v) for k, v in row.items() if v not in ("", None)} for row in csv.DictReader(f)]


def plot_curve(metrics: Path, out: Path, title: str = "", others: dict[str, Path] | None = None) -> None:
    """Write ``out`` (PNG) from a ``metrics.csv``; ``others`` adds more runs' success curves."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = {title or "run": metrics, **(others or {})}
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for name, path in runs.items():
        rows = read_metrics(path)
        x = [r["charts/transitions"] / 1e3 for r in rows]
        top.plot(x, [r.get("eval/success_rate", float("nan")) for r in rows], label=name)
        bottom.plot(x, [r.get("charts/episode_return", float("nan")) for r in rows], label=name)
    rows = read_metrics(metrics)
    for a, b in zip(rows[:-1], rows[1:]):
        if b["charts/stage"] != a["charts/stage"]:
            for ax in (top, bottom):
                ax.axvline(b["charts/transitions"] / 1e3, color="grey", lw=0.5, ls="--")
    top.set_ylabel("evaluation success rate")
    top.set_ylim(-0.02, 1.02)
    bottom.set_ylabel("mean episode return per agent")
    bottom.set_xlabel("transitions (thousands); dashed: next curriculum stage")
    top.legend(loc="best", fontsize="small")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
