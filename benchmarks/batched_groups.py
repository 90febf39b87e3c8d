"""Batched seed groups against in-turn ones: wall time and microseconds per env step per run
against the number of seeds N, and the thesis sweep both ways with its figures.

    python benchmarks/batched_groups.py                        # N = 1 2 4 8 16, 8x8, 200 episodes
    python benchmarks/batched_groups.py --seeds 1 2 4 8 16 32 64
    python benchmarks/batched_groups.py --seeds --sweep        # the 40-run thesis sweep, both ways

For each N, side by side on seeds 0..N-1: ``recipes/train.py seeds=[0..N-1]
seed_group=batched`` and the same group in turn (``seed_group=in_turn``, which trains each run
exactly as alone). Each figure is a whole command's wall time, start-up and imports included.

``--sweep`` times the thesis sweep (16x16 and 8x8, both architectures, seeds 0-9, 1000
episodes) with joblib on every core two ways: one job per seed (``-m seed=0,...,9``, what ``make
sweep SEED_GROUP=none`` runs) and one batched group per config (``seeds=[0,...,9]
seed_group=batched``, what ``make sweep`` runs). Per config it prints each way's solve rate of
the final 100 episodes and the median steps ratio with its 95% bootstrap interval over seeds:
a batched run shares torch's random stream with the others, so it is the same distribution of
runs, not the same runs.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
from pathlib import Path

import numpy as np
import torch
from machine_info import describe_machine
from seed_groups import seed_list, timed

from torchrl_hrl.experiment.bootstrap import bootstrap_interval

TRAIN = str(Path(__file__).resolve().parent.parent / "recipes" / "train.py")
THESIS = ["env=kdt16,kdt8", "worker=separate,multihead"]


def group_steps(group_dir: Path) -> int:
    """The env steps of every run of a group, summed."""
    group = json.loads((group_dir / "group.json").read_text())
    return sum(run["env_steps"] for run in group["runs"].values())


def scaling(counts: list[int], common: list[str]) -> None:
    print("| N | batched s | in turn s | batched / in turn | us per env step per run, batched |")
    print("|---|---|---|---|---|")
    for count in counts:
        seeds = f"seeds={seed_list(list(range(count)))}"
        with tempfile.TemporaryDirectory() as scratch:
            batched, in_turn = Path(scratch) / "batched", Path(scratch) / "in_turn"
            batched_s = timed([*common, seeds, "seed_group=batched", f"hydra.run.dir={batched}"])
            in_turn_s = timed([*common, seeds, f"hydra.run.dir={in_turn}"])
            per_step = 1e6 * batched_s / group_steps(batched)
        print(
            f"| {count} | {batched_s:.1f} | {in_turn_s:.1f} | {batched_s / in_turn_s:.2f} | "
            f"{per_step:.0f} |"
        )


def summaries(sweep_dir: Path) -> dict[str, list[dict]]:
    """The sweep's runs' summaries by ``<env>-<worker>``."""
    found: dict[str, list[dict]] = {}
    for path in sorted(sweep_dir.rglob("summary.json")):
        summary = json.loads(path.read_text())
        config = summary["config"]
        label = f"{config['env']['name']}{config['env']['size']}-{config['worker']['architecture']}"
        found.setdefault(label, []).append(summary)
    return found


def figures(runs: list[dict]) -> str:
    solved = np.mean([run["final100_solve_rate"] for run in runs])
    ratios = [run["final100_steps_ratio"] for run in runs]
    low, high = bootstrap_interval(ratios, np.median)
    ratio = f"{np.median(ratios):.3f} [{low:.3f}, {high:.3f}]"
    return f"{len(runs)} runs, solve {solved:.3f}, ratio {ratio}"


def sweep(common: list[str]) -> None:
    cores = os.cpu_count() or 1
    seeds = list(range(10))
    with tempfile.TemporaryDirectory() as scratch:
        per_seed, batched = Path(scratch) / "per_seed", Path(scratch) / "batched"
        args = ["-m", "hydra/launcher=joblib", *THESIS, *common]
        per_seed_s = timed(
            [*args, f"seed={','.join(map(str, seeds))}", f"hydra.sweep.dir={per_seed}"]
        )
        batched_s = timed(
            [*args, f"seeds={seed_list(seeds)}", "seed_group=batched", f"hydra.sweep.dir={batched}"]
        )
        alone, together = summaries(per_seed), summaries(batched)
    print(f"\nthe thesis sweep, 1000 episodes, seeds 0-9, joblib on {cores} cores:")
    print("| jobs | runs | wall s |")
    print("|---|---|---|")
    print(f"| one per seed | {sum(map(len, alone.values()))} | {per_seed_s:.1f} |")
    print(
        f"| one batched group per config | {sum(map(len, together.values()))} | {batched_s:.1f} |"
    )
    print("\n| config | one per seed | batched |")
    print("|---|---|---|")
    for label in sorted(alone):
        print(f"| {label} | {figures(alone[label])} | {figures(together.get(label, []))} |")


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--seeds", type=int, nargs="*", default=[1, 2, 4, 8, 16])
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--env", default="kdt8")
    parser.add_argument("--sweep", action="store_true", help="the thesis sweep, both ways")
    args = parser.parse_args()
    torch.set_num_threads(1)  # as the recipe's runs: the machine line's probes on one thread
    print(describe_machine())
    quiet = ["logger.progress=false"]
    if args.seeds:
        print(f"\n{args.env}, separate workers, {args.episodes} episodes per run\n")
        scaling(args.seeds, [f"env={args.env}", f"episodes={args.episodes}", *quiet])
    if args.sweep:
        sweep(["episodes=1000", *quiet])


if __name__ == "__main__":
    main()
