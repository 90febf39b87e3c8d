"""Seed groups against one process per seed: wall time and microseconds per env step per run
against the number of seeds N.

    python benchmarks/seed_groups.py                          # N = 1 2 4 8, 8x8, 200 episodes
    python benchmarks/seed_groups.py --seeds 1 2 4 8 16 32 64 --episodes 100
    python benchmarks/seed_groups.py --sweep 10                # and a joblib sweep of 10 seeds
    python benchmarks/seed_groups.py --seeds --sweep 10 --episodes 1000 \
        --sweep-over env=kdt16,kdt8 worker=separate,multihead   # the thesis sweep, both ways

For each N, side by side on the same seeds 0..N-1: ``recipes/train.py seeds=[0..N-1]`` (one
process), then ``recipes/train.py seed=k`` for every k, one process after another (what
``hydra/launcher=basic`` does). Each figure is a whole command's wall time, interpreter start-up
and imports included, so the difference is what a group saves; "runs" is the runs' own wall
time (summary.json's wall_s) summed. Every run is checked to give the same episodes in both, so
the two columns time the same work. Prints the machine line and a Markdown table.

``--sweep S`` then times two joblib sweeps (one job per core) over seeds 0..S-1: one job per
seed (``-m seed=0,1,...``), and one group per core (``-m 'seeds=[0,2,...],[1,3,...]'``), each
from the command's start to its end.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch
from machine_info import describe_machine

TRAIN = str(Path(__file__).resolve().parent.parent / "recipes" / "train.py")


def timed(arguments: list[str]) -> float:
    """The wall time of one ``recipes/train.py`` command, in seconds."""
    start = time.perf_counter()
    subprocess.run([sys.executable, TRAIN, *arguments], check=True, capture_output=True)
    return time.perf_counter() - start


def seed_list(seeds: list[int]) -> str:
    """``seeds`` as a Hydra list value: ``[0,1,2]``."""
    return "[" + ",".join(map(str, seeds)) + "]"


def episodes(run_dir: Path) -> list[dict]:
    """A run's episodes.csv rows without the wall time."""
    with open(run_dir / "episodes.csv", newline="") as handle:
        return [{k: v for k, v in row.items() if k != "wall_s"} for row in csv.DictReader(handle)]


def sweep_runs(sweep_dir: Path) -> dict[tuple[str, int], Path]:
    """The run directories of a sweep by (``<env>-<agent>`` label, seed): a job's own
    (``kdt8-separate-seed3-<digest>``) or a group's seed (``kdt8-separate-seeds1_3-<d>/seed3``)."""
    runs = {}
    for summary in sweep_dir.rglob("summary.json"):
        run_dir = summary.parent
        if run_dir.parent == sweep_dir:  # one job per seed
            label, _, rest = run_dir.name.rpartition("-seed")
            seed = int(rest.split("-")[0])
        else:
            label = run_dir.parent.name.rpartition("-seeds")[0]
            seed = int(run_dir.name.removeprefix("seed"))
        runs[label, seed] = run_dir
    return runs


def sweeps(count: int, common: list[str]) -> None:
    """The two joblib sweeps of ``--sweep``, side by side; their runs are checked alike."""
    cores = os.cpu_count() or 1
    groups = [list(range(core, count, cores)) for core in range(min(cores, count))]
    with tempfile.TemporaryDirectory() as scratch:
        per_seed, grouped = Path(scratch) / "per_seed", Path(scratch) / "grouped"
        seeds = ",".join(map(str, range(count)))
        per_seed_s = timed(["-m", *common, f"seed={seeds}", f"hydra.sweep.dir={per_seed}"])
        values = ",".join(seed_list(group) for group in groups)
        grouped_s = timed(["-m", *common, f"seeds={values}", f"hydra.sweep.dir={grouped}"])
        alone, inside = sweep_runs(per_seed), sweep_runs(grouped)
        if alone.keys() != inside.keys():
            raise SystemExit("the two sweeps did not train the same runs")
        for key, run_dir in alone.items():
            if episodes(run_dir) != episodes(inside[key]):
                raise SystemExit(f"{key}: the grouped sweep's run differs")
    print(f"\njoblib sweep ({' '.join(common)}), seeds 0-{count - 1}, on {cores} cores:")
    print("| jobs | runs | wall s |")
    print("|---|---|---|")
    print(f"| one per seed | {len(alone)} | {per_seed_s:.1f} |")
    print(f"| one group per core ({len(groups)} per config) | {len(inside)} | {grouped_s:.1f} |")


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--seeds", type=int, nargs="*", default=[1, 2, 4, 8])
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--env", default="kdt8")
    parser.add_argument("--sweep", type=int, default=0, help="seeds of the joblib sweeps")
    parser.add_argument(
        "--sweep-over",
        nargs="+",
        default=["env=kdt8"],
        help="the sweeps' other overrides (the thesis: env=kdt16,kdt8 worker=separate,multihead)",
    )
    args = parser.parse_args()
    torch.set_num_threads(1)  # as the recipe's runs: the machine line's probes on one thread
    print(describe_machine())
    common = [f"env={args.env}", f"episodes={args.episodes}", "logger.progress=false"]
    if args.seeds:
        print(f"{args.env}, separate workers, {args.episodes} episodes per run\n")
        print(
            "| N | group s | runs s | separate processes s | group / separate "
            "| us per env step per run |"
        )
        print("|---|---|---|---|---|---|")
    for count in args.seeds:
        seeds = list(range(count))
        with tempfile.TemporaryDirectory() as scratch:
            group_dir = Path(scratch) / "group"
            group_s = timed([*common, f"seeds={seed_list(seeds)}", f"hydra.run.dir={group_dir}"])
            separate_s = sum(
                timed([*common, f"seed={seed}", f"hydra.run.dir={Path(scratch) / str(seed)}"])
                for seed in seeds
            )
            group = json.loads((group_dir / "group.json").read_text())
            for seed in seeds:
                if episodes(group_dir / f"seed{seed}") != episodes(Path(scratch) / str(seed)):
                    raise SystemExit(f"seed {seed}: the group's run differs from the run alone")
        runs_s = sum(run["wall_s"] for run in group["runs"].values())
        env_steps = sum(run["env_steps"] for run in group["runs"].values())
        per_step = 1e6 * group_s / env_steps  # a run's env steps, each run counted
        print(
            f"| {count} | {group_s:.1f} | {runs_s:.1f} | {separate_s:.1f} | "
            f"{group_s / separate_s:.2f} | {per_step:.0f} |"
        )
    if args.sweep:
        sweeps(args.sweep, [*args.sweep_over, *common[1:]])


if __name__ == "__main__":
    main()
