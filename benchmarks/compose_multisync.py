"""The loop of examples/compose_by_hand.py, built from constructor defaults and run by a stock
torchrl MultiSyncCollector seeded the TorchRL way, against recipes/train.py's multisync runs on
the same seeds and budget (issue 27's check that a hand-built loop learns like the recipe).

    python benchmarks/compose_multisync.py --seeds 0 1 2 3 4 --episodes 1000 --workers 2

Prints, for each side, the final-100 solve rate and steps ratio of every seed, then their
medians with 95% bootstrap intervals over seeds, and the machine line.
"""

from __future__ import annotations

import argparse
import csv
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from machine_info import describe_machine

from torchrl_hrl.experiment.bootstrap import bootstrap_interval

ROOT = Path(__file__).resolve().parents[1]


def by_hand(seed: int, episodes: int, workers: int) -> tuple[float, float]:
    """The example's final-100 solve rate and steps ratio (run as a script: its collector's
    workers unpickle its env factory from ``__main__``)."""
    result = subprocess.run(
        [
            sys.executable,
            str(ROOT / "examples" / "compose_by_hand.py"),
            f"--seed={seed}",
            f"--episodes={episodes}",
            f"--workers={workers}",
        ],
        check=True,
        capture_output=True,
        text=True,
    )
    last = result.stdout.strip().splitlines()[-1]  # "... 97% solved, ... steps ratio 1.234"
    match = re.search(r"(\d+)% solved, .* steps ratio ([\d.]+)", last)
    return int(match.group(1)) / 100, float(match.group(2))


def recipe(seed: int, episodes: int, workers: int) -> tuple[float, float]:
    """The recipe's final-100 solve rate and steps ratio, from its episodes.csv."""
    with tempfile.TemporaryDirectory() as run_dir:
        subprocess.run(
            [
                sys.executable,
                str(ROOT / "recipes" / "train.py"),
                "env=kdt8",
                f"seed={seed}",
                f"episodes={episodes}",
                "collector.kind=multisync",
                f"collector.workers={workers}",
                "logger.progress=false",
                "checkpoint_every=0",
                f"hydra.run.dir={run_dir}",
            ],
            check=True,
            capture_output=True,
        )
        with open(Path(run_dir) / "episodes.csv") as file:
            last = [{k: float(v) for k, v in row.items()} for row in csv.DictReader(file)][-100:]
    solve = float(np.mean([row["solved"] for row in last]))
    ratio = float(np.mean([row["steps"] / max(row["optimal_steps"], 1) for row in last]))
    return solve, ratio


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    for name, run in (("by hand", by_hand), ("recipe", recipe)):
        figures = [run(seed, args.episodes, args.workers) for seed in args.seeds]
        for seed, (solve, ratio) in zip(args.seeds, figures):
            print(f"{name}: seed {seed}: final-100 solve rate {solve:.2f}, steps ratio {ratio:.3f}")
        for index, figure in enumerate(("solve rate", "steps ratio")):
            values = [f[index] for f in figures]
            low, high = bootstrap_interval(values, np.median)
            print(f"{name}: median {figure} {np.median(values):.3f} [{low:.3f}, {high:.3f}]")
    print(describe_machine())


if __name__ == "__main__":
    main()
