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


DODGE = 1.04
"""Each policy's points on the swarm-size axis are this factor apart."""
MARKERS = ("o", "s", "^", "v", "D", "P")


def plot_scaling(rows: list[dict], out: Path, title: str = "") -> None:
    """Write ``out`` (PNG): success and collision rates (with their 95 % intervals) against the
    number of agents, one line per policy, from ``swarm eval`` rows of random swarms."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (success, collide) = plt.subplots(1, 2, figsize=(11, 4.5), sharex=True)
    policies = list(dict.fromkeys(r["policy"] for r in rows))
    for k, policy in enumerate(policies):
        mine = sorted((r for r in rows if r["policy"] == policy), key=lambda r: r["agents"])
        # each policy a little to the side (on the log axis), so that equal rates do not hide each other
        n = [r["agents"] * DODGE ** (k - (len(policies) - 1) / 2) for r in mine]
        for ax, key, ci in ((success, "success_rate", "success_ci"), (collide, "collision_rate", "collision_ci")):
            value = [100 * r[key] for r in mine]
            below = [100 * max(0.0, r[key] - r[ci][0]) for r in mine]
            above = [100 * max(0.0, r[ci][1] - r[key]) for r in mine]
            ax.errorbar(n, value, yerr=[below, above], marker=MARKERS[k % len(MARKERS)], capsize=3, label=policy)
    for ax, what in ((success, "success"), (collide, "episodes with a collision")):
        ax.set(xscale="log", xlabel="agents (N)", ylabel=f"{what} (%)", ylim=(-3, 103), title=what)
        ax.set_xticks(sorted({r["agents"] for r in rows}), [str(n) for n in sorted({r["agents"] for r in rows})])
        ax.minorticks_off()
        ax.grid(alpha=0.3)
    success.legend(fontsize="small")
    fig.suptitle(title or "random swarms: 95 % intervals (Wilson)")
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
