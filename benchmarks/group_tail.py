"""What a batched group's collector step costs while all, some or one of its runs still learn,
against its slowest seed trained alone.

    python benchmarks/group_tail.py                      # 10 seeds of 8x8, 1000 episodes
    python benchmarks/group_tail.py --seeds 4 --episodes 200 --over env=kdt16
    python benchmarks/group_tail.py --group DIR          # a finished group's directory only

A batched group (``recipes/train.py seeds=[...] seed_group=batched``) lasts as long as its
slowest run: the runs that have their episodes stop learning, but their grids keep stepping
with the others'. Every run steps as many env steps as the group, so a run's finish
(``group.json``: its ``env_steps`` and the group's ``wall_s`` at that moment) marks where the
group's collector steps stop carrying its learning. Between consecutive finishes, the table
gives the collector steps (env steps per run over the grids per run), their seconds and the
milliseconds per collector step. The first span starts at the training loop's start (imports
and building are not in ``wall_s``).

Then the slowest seed runs alone (``seed=<it>``, the same episodes and overrides): its
milliseconds per collector step of its own grids set a floor that the group's cost per step
would have to go below for the group to end before that seed alone would. Prints the machine
line and Markdown tables.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import torch
from machine_info import describe_machine
from seed_groups import seed_list, timed


def finishes(group_dir: Path) -> tuple[list[tuple[int, float]], int]:
    """Each run's (env steps, training wall s) at its finish, in order of finish; and the grids
    per run."""
    group = json.loads((group_dir / "group.json").read_text())
    ends = sorted((run["env_steps"], run["wall_s"]) for run in group["runs"].values())
    some_run = next(iter(group["runs"]))
    summary = json.loads((group_dir / some_run / "summary.json").read_text())
    return ends, summary["config"]["env"]["num_envs"]


def spans(ends: list[tuple[int, float]], grids: int) -> list[tuple[int, int, float]]:
    """(runs still learning, collector steps, seconds) between consecutive finishes."""
    rows, steps_before, wall_before = [], 0, 0.0
    for finished, (env_steps, wall_s) in enumerate(ends):
        steps = (env_steps - steps_before) // grids
        if steps > 0:
            rows.append((len(ends) - finished, steps, wall_s - wall_before))
        steps_before, wall_before = env_steps, wall_s
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10, help="seeds 0..N-1 (default 10)")
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--over", nargs="*", default=["env=kdt8"], help="overrides of every run")
    parser.add_argument("--group", type=Path, help="a finished batched group's directory")
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(describe_machine())
    common = [*args.over, f"episodes={args.episodes}", "logger.backend=none"]
    with tempfile.TemporaryDirectory() as scratch:
        group_dir = args.group
        if group_dir is None:
            group_dir = Path(scratch) / "group"
            seeds = seed_list(list(range(args.seeds)))
            wall = timed(
                [*common, f"seeds={seeds}", "seed_group=batched", f"hydra.run.dir={group_dir}"]
            )
            print(f"\ngroup of {args.seeds} seeds ({' '.join(common)}): command {wall:.1f} s")
        ends, grids = finishes(group_dir)
        print("\n| runs learning | collector steps | s | ms per collector step |")
        print("|---|---|---|---|")
        for learning, steps, seconds in spans(ends, grids):
            print(f"| {learning} | {steps} | {seconds:.1f} | {1e3 * seconds / steps:.1f} |")
        if args.group is not None:
            return
        group = json.loads((group_dir / "group.json").read_text())
        slowest = max(group["runs"], key=lambda name: group["runs"][name]["env_steps"])
        seed = int(slowest.removeprefix("seed"))
        alone_dir = Path(scratch) / "alone"
        wall = timed([*common, f"seed={seed}", f"hydra.run.dir={alone_dir}"])
        alone = json.loads((alone_dir / "summary.json").read_text())
        steps = alone["env_steps"] // grids
        print(
            f"\nthe slowest seed ({seed}) alone: command {wall:.1f} s, {alone['env_steps']} env "
            f"steps in {alone['wall_s']:.1f} s of training, "
            f"{1e3 * alone['wall_s'] / steps:.1f} ms per collector step of its {grids} grids; "
            f"in the group it took {group['runs'][slowest]['env_steps']} env steps"
        )


if __name__ == "__main__":
    main()
