"""Whole training runs of two checkouts side by side: is this commit slower than that one?

    git worktree add --detach /tmp/base 3441bcd        # the commit to compare against
    python benchmarks/compare_commits.py /tmp/base     # 8x8, 1000 episodes, 3 pairs
    python benchmarks/compare_commits.py /tmp/base --pairs 5 -- env=kdt16

Each pair runs ``recipes/train.py`` of both checkouts as whole processes, one after the other
(which goes first alternates, so both see the same load), on the same seed and overrides, with
this interpreter and each checkout's own code first on ``PYTHONPATH``. Prints per pair the
process wall time and the trainer's own ``wall_s`` (summary.json), the medians and their ratio
(this checkout over the other), whether the runs' episodes are the same, and the machine line.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from machine_info import describe_machine

HERE = Path(__file__).resolve().parents[1]
QUIET = ["logger.progress=false", "logger.backend=none", "checkpoint_every=0"]


def run(checkout: Path, seed: int, overrides: list[str], work: Path) -> dict:
    run_dir = work / f"{checkout.name}-{seed}-{time.monotonic_ns()}"
    command = [sys.executable, str(checkout / "recipes" / "train.py"), f"seed={seed}"]
    command += [*QUIET, *overrides, f"hydra.run.dir={run_dir}"]
    env = os.environ | {"PYTHONPATH": str(checkout)}
    start = time.perf_counter()
    subprocess.run(command, env=env, cwd=work, check=True, capture_output=True)
    process_s = time.perf_counter() - start
    summary = json.loads((run_dir / "summary.json").read_text())
    with open(run_dir / "episodes.csv") as handle:
        episodes = [
            {k: v for k, v in row.items() if k != "wall_s"} for row in csv.DictReader(handle)
        ]
    return {"process_s": process_s, "wall_s": summary["wall_s"], "episodes": episodes}


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("other", type=Path, help="the checkout to compare against")
    parser.add_argument("--pairs", type=int, default=3, help="pairs of runs (seeds 0, 1, ...)")
    parser.add_argument("overrides", nargs="*", help="train.py overrides for both")
    args = parser.parse_args()
    if args.pairs < 1:
        parser.error("--pairs must be at least 1")
    if not (args.other / "recipes" / "train.py").is_file():
        parser.error(f"{args.other} has no recipes/train.py")
    checkouts = {"this": HERE, "other": args.other.resolve()}
    results: dict[str, list[dict]] = {name: [] for name in checkouts}
    with tempfile.TemporaryDirectory() as work:
        for seed in range(args.pairs):
            order = list(checkouts) if seed % 2 == 0 else list(reversed(checkouts))
            for name in order:
                results[name].append(run(checkouts[name], seed, args.overrides, Path(work)))
            same = results["this"][-1]["episodes"] == results["other"][-1]["episodes"]
            print(
                f"seed {seed}: process {results['this'][-1]['process_s']:.1f} s (this) / "
                f"{results['other'][-1]['process_s']:.1f} s (other), trainer "
                f"{results['this'][-1]['wall_s']:.1f} / {results['other'][-1]['wall_s']:.1f} s, "
                f"episodes {'the same' if same else 'DIFFERENT'}",
                flush=True,
            )
    for figure in ("process_s", "wall_s"):
        this = statistics.median(r[figure] for r in results["this"])
        other = statistics.median(r[figure] for r in results["other"])
        print(f"median {figure}: {this:.2f} (this) / {other:.2f} (other), ratio {this / other:.3f}")
    print(f"this: {HERE}; other: {checkouts['other']}; overrides: {' '.join(args.overrides)}")
    print(describe_machine())


if __name__ == "__main__":
    main()
