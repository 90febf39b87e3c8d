"""Seed groups against one process per seed: wall time and microseconds per env step per run
against the number of seeds N.

    python benchmarks/seed_groups.py                          # N = 1 2 4 8, 8x8, 200 episodes
    python benchmarks/seed_groups.py --seeds 1 2 4 8 16 32 64 --episodes 100

For each N, side by side on the same seeds 0..N-1: ``recipes/train.py seeds=[0..N-1]`` (one
process), then ``recipes/train.py seed=k`` for every k, one process after another (what
``hydra/launcher=basic`` does). Each figure is a whole command's wall time, interpreter start-up
and imports included, so the difference is what a group saves; "runs" is the runs' own wall
time (summary.json's wall_s) summed. Every run is checked to give the same episodes in both, so
the two columns time the same work. Prints the machine line and a Markdown table.
"""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from machine_info import describe_machine

TRAIN = str(Path(__file__).resolve().parent.parent / "recipes" / "train.py")


def timed(arguments: list[str]) -> float:
    """The wall time of one ``recipes/train.py`` command, in seconds."""
    start = time.perf_counter()
    subprocess.run([sys.executable, TRAIN, *arguments], check=True, capture_output=True)
    return time.perf_counter() - start


def episodes(run_dir: Path) -> list[dict]:
    with open(run_dir / "episodes.csv", newline="") as handle:
        return [{k: v for k, v in row.items() if k != "wall_s"} for row in csv.DictReader(handle)]


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 4, 8])
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--env", default="kdt8")
    args = parser.parse_args()
    print(describe_machine())
    print(f"{args.env}, separate workers, {args.episodes} episodes per run\n")
    print(
        "| N | group s | runs s | separate processes s | group / separate "
        "| us per env step per run |"
    )
    print("|---|---|---|---|---|---|")
    common = [f"env={args.env}", f"episodes={args.episodes}", "logger.progress=false"]
    for count in args.seeds:
        seeds = list(range(count))
        with tempfile.TemporaryDirectory() as scratch:
            group_dir = Path(scratch) / "group"
            seeds_override = "seeds=[" + ",".join(map(str, seeds)) + "]"
            group_s = timed([*common, seeds_override, f"hydra.run.dir={group_dir}"])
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


if __name__ == "__main__":
    main()
