"""Issue 26's "10 seeds of 8x8" as whole commands, three ways side by side, in alternating rounds.

    python benchmarks/ten_seeds.py                 # 3 rounds, 10 seeds, 8x8, 1000 episodes
    python benchmarks/ten_seeds.py --rounds 5 --over worker=multihead

The ways, each a whole ``recipes/train.py`` command (interpreter start-up and imports in):

- ``one group``: ``seeds=[0,...,9] seed_group=batched``, one process on one core;
- ``groups, fork``: one batched group per core (``-m 'seeds=[0,2,...],[1,3,...]'``) under
  ``hydra/launcher=fork``, each group in a process forked from the sweep's;
- ``groups, joblib``: the same groups under joblib, whose loky workers import torch each.

This machine's speed drifts by a third from one minute to the next, so the ways alternate
within each round and the table gives every round's figures beside the medians. The slowest
run's training (its summary.json ``wall_s``) is printed with each command: a group lasts as
long as its slowest seed. Per way it also prints the final 100 episodes' solve rate and the
median steps ratio with its 95% bootstrap interval over seeds (runs that share a process share
torch's random stream: each way is a draw of the same distribution of runs, not the same runs).
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
from pathlib import Path

import torch
from batched_groups import figures
from machine_info import describe_machine
from seed_groups import seed_list, timed

from hydra_plugins.torchrl_hrl_fork_launcher.fork_launcher import usable_cores


def ways(seeds: list[int], cores: int) -> dict[str, list[str]]:
    """Each way's command-line arguments, before the output directory."""
    groups = [seeds[core::cores] for core in range(min(cores, len(seeds)))]
    split = ",".join(seed_list(group) for group in groups)
    return {
        "one group": [f"seeds={seed_list(seeds)}", "seed_group=batched"],
        "groups, fork": ["-m", "hydra/launcher=fork", f"seeds={split}", "seed_group=batched"],
        "groups, joblib": ["-m", "hydra/launcher=joblib", f"seeds={split}", "seed_group=batched"],
    }


def runs_of(directory: Path) -> list[dict]:
    return [json.loads(path.read_text()) for path in sorted(directory.rglob("seed*/summary.json"))]


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--over", nargs="*", default=["env=kdt8"], help="overrides of every way")
    args = parser.parse_args()
    torch.set_num_threads(1)  # as the recipe's runs: the machine line's probes on one thread
    print(describe_machine())
    common = [*args.over, f"episodes={args.episodes}", "logger.progress=false"]
    cores = usable_cores()
    commands = ways(list(range(args.seeds)), cores)
    print(f"\n{args.seeds} seeds, {' '.join(common)}, {cores} cores, {args.rounds} rounds\n")
    print("| round | way | command s | slowest run's training s |")
    print("|---|---|---|---|")
    seconds: dict[str, list[float]] = {name: [] for name in commands}
    last_runs: dict[str, list[dict]] = {}
    for round_number in range(1, args.rounds + 1):
        for name, arguments in commands.items():
            with tempfile.TemporaryDirectory() as scratch:
                directory = Path(scratch) / "out"
                where = "hydra.sweep.dir" if "-m" in arguments else "hydra.run.dir"
                wall = timed([*arguments, *common, f"{where}={directory}"])
                runs = runs_of(directory)
            slowest = max(run["wall_s"] for run in runs)
            seconds[name].append(wall)
            last_runs[name] = runs
            print(f"| {round_number} | {name} | {wall:.1f} | {slowest:.1f} |", flush=True)
    print("\n| way | median command s | range s | figures of the last round |")
    print("|---|---|---|---|")
    for name, values in seconds.items():
        print(
            f"| {name} | {statistics.median(values):.1f} | {min(values):.1f}-{max(values):.1f} | "
            f"{figures(last_runs[name])} |"
        )


if __name__ == "__main__":
    main()
