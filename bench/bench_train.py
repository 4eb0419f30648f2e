"""Wall-clock to the success targets: ``swarm train`` with the default config and seed, on this
machine, until its early stop (the last curriculum stage and every one of
``agents.learning.train_config.VALIDATION_CASES``, random swarms, at >= ``stop_at`` success), or a finished run's
``metrics.csv`` re-read.
The baseline is the issue's goal, 30 minutes; the ratio is goal / measured (above 1 is faster).

    python bench/bench_train.py [--out-dir DIR] [--metrics runs/train/navigation/metrics.csv]
"""

from __future__ import annotations

import argparse
from pathlib import Path

GOAL_S = 30 * 60


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out-dir", default="runs/bench_train")
    p.add_argument("--metrics", type=Path, help="report this finished run instead of training")
    args = p.parse_args()
    if args.metrics is None:
        from agents.learning.train import Trainer
        from agents.learning.train_config import TrainConfig

        trainer = Trainer(TrainConfig(out_dir=args.out_dir), progress_bar=True)
        trainer.run()
        args.metrics = trainer.out / "metrics.csv"
    from agents.learning.plots import read_metrics
    from agents.learning.train_config import VALIDATION_CASES, TrainConfig

    rows = read_metrics(args.metrics)
    keys = ["eval/success_rate"] + [f"val/random_{n}_{speed:g}" for n, speed in VALIDATION_CASES]
    reached = [r for r in rows if all(r.get(k, 0.0) >= TrainConfig.stop_at for k in keys)]
    row = reached[0] if reached else max(rows, key=lambda r: min(r.get(k, 0.0) for k in keys))
    wall = row["charts/wall_s"]
    worst = min(row.get(k, 0.0) for k in keys)
    verdict = "targets reached" if reached else "targets NOT reached; best evaluation"
    print(
        f"{verdict} at {row['charts/transitions']:.0f} "
        f"transitions, {wall / 60:.1f} min (worst target {worst:.0%}); goal {GOAL_S / 60:.0f} min: "
        f"ratio {GOAL_S / wall:.2f}x; the run's total {rows[-1]['charts/wall_s'] / 60:.1f} min"
    )


if __name__ == "__main__":
    main()
