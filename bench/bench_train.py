"""Wall-clock to the success targets: ``swarm train`` with the default config and seed, on this
machine, until its early stop (the last curriculum stage and every one of ``agents.train.STOP_CASES``
at >= ``stop_at`` success: the paper's 3-agent scenarios at 1 and 12 m/s and the 6-, 10- and
50-agent formations), or a finished run's ``metrics.csv`` re-read.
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
        from agents.train import TrainConfig, Trainer

        trainer = Trainer(TrainConfig(out_dir=args.out_dir), progress_bar=True)
        trainer.run()
        args.metrics = trainer.out / "metrics.csv"
    from agents.plots import read_metrics
    from agents.train import STOP_CASES, TrainConfig

    rows = read_metrics(args.metrics)
    last = rows[-1]
    keys = ["eval/success_rate"] + [f"eval/{name}_{speed:g}" for name, speed in STOP_CASES]
    reached = all(last.get(k, 0.0) >= TrainConfig.stop_at for k in keys)
    wall = last["charts/wall_s"]
    print(f"transitions {last['charts/transitions']:.0f}, stage {last['charts/stage']:.0f}, wall {wall / 60:.1f} min, "
          f"targets {'reached' if reached else 'NOT reached'}; goal {GOAL_S / 60:.0f} min: ratio {GOAL_S / wall:.2f}x")


if __name__ == "__main__":
    main()
