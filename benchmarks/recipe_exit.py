"""How long a process takes to end once its work is written: the interpreter's finalization.

    python benchmarks/recipe_exit.py              # three rounds, about a minute
    python benchmarks/recipe_exit.py --rounds 1

Two measurements, each in a fresh interpreter, alternating:

- ``import torch, tensordict, torchrl`` and nothing else, ended by falling off the end of the
  script (Python's finalization) or by ``process_exit.leave`` (``atexit`` handlers, flushed
  streams, ``os._exit``): the seconds from the script's last line to the end of the process;
- ``recipes/train.py`` on 8x8 for 30 episodes (as the recipes end now, through ``leave``): the
  seconds from the last write of ``summary.json`` to the end of the process, and the whole
  command.

Prints the machine line and one line per round.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch
from machine_info import describe_machine

ROOT = Path(__file__).resolve().parent.parent
IMPORTS = "import time, torch, tensordict, torchrl\n"
ENDINGS = {
    "finalization": IMPORTS + "print(time.time(), flush=True)\n",
    "leave": IMPORTS
    + "from torchrl_hrl.experiment.cli.process_exit import leave\n"
    + "print(time.time(), flush=True)\nleave(0)\n",
}


def after_last_line(source: str) -> float:
    """Seconds from the script's last printed time to the end of its process."""
    done = subprocess.run(
        [sys.executable, "-c", source], capture_output=True, text=True, check=True, cwd=ROOT
    )
    ended = time.time()
    return ended - float(done.stdout.strip().splitlines()[-1])


def train_command(run_dir: Path) -> tuple[float, float]:
    """A 30-episode 8x8 run: seconds from its ``summary.json`` to the end, and in all."""
    started = time.time()
    subprocess.run(
        [
            sys.executable,
            "recipes/train.py",
            "episodes=30",
            "logger.progress=false",
            f"hydra.run.dir={run_dir}",
        ],
        capture_output=True,
        check=True,
        cwd=ROOT,
    )
    ended = time.time()
    return ended - (run_dir / "summary.json").stat().st_mtime, ended - started


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)  # as the recipes run
    print(describe_machine())
    with tempfile.TemporaryDirectory() as scratch:
        for round_ in range(args.rounds):
            ends = {name: after_last_line(source) for name, source in ENDINGS.items()}
            after, whole = train_command(Path(scratch) / f"run{round_}")
            print(
                f"round {round_ + 1}: after the last line, finalization {ends['finalization']:.2f} "
                f"s, leave {ends['leave']:.2f} s; recipes/train.py (30 episodes) ends "
                f"{after:.2f} s after its summary.json, {whole:.1f} s in all"
            )


if __name__ == "__main__":
    main()
