"""Golden runs: short runs of the recipes whose episodes must not move when code moves.

    python tests/golden_runs.py            # run them all, compare with the recorded ones
    python tests/golden_runs.py --record   # record them anew (only on purpose, and say so)

Each run is a recipe's command line (``RUNS``) composed as the recipe composes it and trained
through the calls the recipe makes (``Trainer.from_config``, ``run_transfer``), in this process:
a fresh interpreter per run (imports and Hydra, 5-7 s on the 2-core machine) made this check
157 s of the suite's CPU, against 110 s in process, and the recipes' own wrapping (signals,
locks, exit codes) moves no episode and has tests of its own. Each run writes its
``episodes.csv`` (every ``episodes.csv`` of a transfer run); the comparison is of those files
less their ``wall_s`` column, bit for bit, against ``tests/golden/<name>/``.
``tests/test_golden_runs.py`` runs the same comparison in the test suite.
"""

from __future__ import annotations

import argparse
import csv
import io
import sys
import tempfile
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir

from torchrl_hrl.experiment import Trainer
from torchrl_hrl.experiment.cli.command_line import CONFIG_DIR, validated_config
from torchrl_hrl.experiment.cli.config_store import register_configs
from torchrl_hrl.experiment.config import TrainRunConfig, TransferRunConfig
from torchrl_hrl.experiment.transfer import run_transfer

register_configs()  # the structured configs the recipes' YAML names, as each recipe does
GOLDEN = Path(__file__).resolve().parent / "golden"
QUIET = ["logger.progress=false", "checkpoint_every=0"]

RUNS: dict[str, tuple[str, list[str]]] = {
    "kdt8-separate": ("train.py", ["env=kdt8", "worker=separate", "seed=0", "episodes=60"]),
    "kdt8-multihead": ("train.py", ["env=kdt8", "worker=multihead", "seed=2", "episodes=60"]),
    "kdt16-separate": ("train.py", ["env=kdt16", "worker=separate", "seed=1", "episodes=40"]),
    "kdt16-multihead": ("train.py", ["env=kdt16", "worker=multihead", "seed=0", "episodes=40"]),
    "kdt8-multisync": (
        "train.py",
        ["env=kdt8", "collector.kind=multisync", "collector.workers=2", "episodes=40"],
    ),
    "minigrid-doorkey8": (
        "train.py",
        ["env=minigrid", "env.id=MiniGrid-DoorKey-8x8-v0", "env.num_envs=8", "episodes=24"],
    ),
    "kdt8-flat_ppo": ("train.py", ["env=kdt8", "agent=flat_ppo", "episodes=40"]),
    "kdt8-flat_sil": ("train.py", ["env=kdt8", "agent=flat_sil", "episodes=40"]),
    "kdt8-graph": ("train.py", ["env=kdt8", "env.compression=graph", "episodes=40"]),
    # recorded before transfer.keep_navigation existed: every kept option dormant
    "kdt8-transfer": (
        "transfer.py",
        ["env=kdt8", "tasks=2", "episodes=24", "env.num_envs=8", "transfer.keep_navigation=false"],
    ),
    "kdt8-transfer-navigation": (
        "transfer.py",
        ["env=kdt8", "tasks=2", "episodes=24", "env.num_envs=8"],
    ),
}


def without_wall_time(path: Path) -> str:
    """``episodes.csv`` less its ``wall_s`` column, as text."""
    rows = list(csv.reader(path.read_text().splitlines()))
    keep = [i for i, name in enumerate(rows[0]) if name != "wall_s"]
    out = io.StringIO()
    csv.writer(out, lineterminator="\n").writerows([[row[i] for i in keep] for row in rows])
    return out.getvalue()


def episodes_of(run_dir: Path) -> dict[str, str]:
    """Every ``episodes.csv`` under ``run_dir``, by its path relative to it."""
    return {
        str(path.relative_to(run_dir)).replace("/", "__"): without_wall_time(path)
        for path in sorted(run_dir.rglob("episodes.csv"))
        if "logs" not in path.relative_to(run_dir).parts
    }


def run(name: str, work: Path) -> dict[str, str]:
    """Run ``name`` into ``work/<name>`` as its recipe would, and return its episodes."""
    recipe, overrides = RUNS[name]
    config_name = recipe.removesuffix(".py")
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        composed = compose(config_name=config_name, overrides=[*overrides, *QUIET])
    run_dir = work / name
    if config_name == "train":
        run_dir.mkdir()
        Trainer.from_config(
            validated_config(composed, TrainRunConfig).train_config(), run_dir
        ).train()
    else:
        config = validated_config(composed, TransferRunConfig)
        run_transfer(
            config.train_config(),
            config.tasks,
            run_dir,
            config.transfer,
            task_stride=config.task_stride,
        )
    return episodes_of(run_dir)


def recorded(name: str) -> dict[str, str]:
    return {path.name: path.read_text() for path in sorted((GOLDEN / name).glob("*.csv"))}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--record", action="store_true", help="record the runs anew")
    parser.add_argument("names", nargs="*", default=list(RUNS), help="runs (default: all)")
    args = parser.parse_args()
    torch.set_num_threads(1)  # as the recipes run
    failed = []
    with tempfile.TemporaryDirectory() as work:
        for name in args.names:
            episodes = run(name, Path(work))
            if args.record:
                target = GOLDEN / name
                target.mkdir(exist_ok=True)
                for old in target.glob("*.csv"):
                    old.unlink()
                for file, text in episodes.items():
                    (target / file).write_text(text)
                print(f"{name}: recorded {len(episodes)} file(s)")
            elif episodes == recorded(name):
                print(f"{name}: same episodes")
            else:
                failed.append(name)
                print(f"{name}: DIFFERENT episodes")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
