"""Faults and bad inputs against the recipes, counted as docs/RELIABILITY.md reports them.

Faults, each on a tiny run of its own in a process group of its own: for every collector kind,
SIGINT to the group (a terminal's Ctrl-C) and SIGTERM to the learner while it runs, SIGINT while
it imports torch and while it is built, and kill -9 at a random moment; then the same for a
transfer run and a joblib sweep's SIGINT. A fault is survived when the run stopped with its one
line and exit code (kill -9: none) and the resumed run ended at its budget with the episodes
before the fault kept (the reproducible kinds, one process and multisync, and kill -9: exactly
as the uninterrupted run of the kind). Bad inputs go through the recipe's command-line check:
one line, a traceback, or accepted.

    python benchmarks/fault_campaign.py [--kinds single,multisync,multiasync] [--seed 0]

Prints one line per fault and the totals; exit 1 if any fault was not survived.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parent.parent
TRAIN, TRANSFER = (str(ROOT / "recipes" / f"{name}.py") for name in ("train", "transfer"))
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}
TINY = ["env.num_envs=4", "replay.batch_size=32", "logger.progress=false", "checkpoint_every=4"]
EPISODES = 24
#: the kinds whose runs are reproducible: a resumed run must end as the uninterrupted one
EXACT_KINDS = ("single", "multisync")
BAD_INPUTS = [
    "seed=-1", "seed=2^64", "seed=abc", "seed=null", "~seed", "episodes=0", "episodes=-3",
    "loss.lr=inf", "loss.lr=nan", "loss.lr=1e30", "loss.lr=0", "manager.success_reward=1e308",
    "manager.task_success_reward=1e39", "manager.capacity=1", "manager.gamma=2",
    "env.slip=1.5", "env.size=3", "env.size=4000", "env.size=200", "env.num_envs=0",
    "env.max_steps=0", "env.region_size=3", "worker.hidden=0", "worker.hidden=100000",
    "collector.kind=foo", "collector.workers=0", "collector.workers=3",
    "collector.kind=multisync collector.workers=64 env.num_envs=64",
    "collector.steps_per_discovery=3", "replay.batch_size=0", "replay.alpha=2",
    "logger.backend=foo", "device=foo", "device=cuda:7", "+foo=1", "loss.lrr=0.5",
    "worker=transformer", "env.slip=0.1,0.3", "resume=/nonexistent/run",
    "resume=/tmp/é", "hydra.run.dir=/tmp/run!", "preflight.first_episode_s=0",
    "preflight.first_episode_s=-1", "overwrite=true resume=/tmp/x", "agent=flat_ppo loss.lr=0.01",
    "agent=flat_ppo collector.kind=multisync", "budget.env_steps=0", "episodes=null",
    "checkpoint_every=-1", "env.keep_door=true",
]  # fmt: skip


def episodes(run_dir: Path) -> list[dict]:
    path = run_dir / "episodes.csv"
    if not path.exists():
        return []
    with open(path, newline="") as handle:
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(handle)]


def lines(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if line.strip() and "[torchrl][" not in line]


def start(recipe: str, args: list[str]) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, recipe, *args],
        env=ENV,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )


def finish(recipe: str, args: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, recipe, *args], env=ENV, capture_output=True, text=True, timeout=900
    )


def wait_until(condition, timeout: float = 300) -> None:
    deadline = time.monotonic() + timeout
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.05)


def train_fault(
    kind: str, fault: str, work: Path, reference: list[dict] | None, rng
) -> tuple[bool, str]:
    """One fault on a run of ``kind``; whether it was survived, and what happened.
    ``reference``: the uninterrupted run's episodes, for a kind in :data:`EXACT_KINDS`."""
    run_dir = work / f"{kind}-{fault}"
    args = [f"collector.kind={kind}", *TINY, f"episodes={EPISODES}"]
    process = start(TRAIN, [*args, f"hydra.run.dir={run_dir}"])
    moment = {
        "sigint-importing": lambda: time.sleep(1.0) is None,  # past the interpreter's start
        "sigint-building": lambda: (run_dir / ".run_files.json").exists(),
    }.get(fault, lambda: len(episodes(run_dir)) >= 4)
    if fault == "kill9":  # once a random number of episodes have ended, a random moment later
        target = rng.randint(1, EPISODES - 4)
        wait_until(lambda: len(episodes(run_dir)) >= target)
        time.sleep(rng.uniform(0.0, 0.5))
    else:
        wait_until(moment)
    number = {"sigterm-main": signal.SIGTERM, "kill9": signal.SIGKILL}.get(fault, signal.SIGINT)
    if fault == "sigterm-main" or fault == "kill9":
        process.send_signal(number)
    else:
        os.killpg(process.pid, number)
    _, stderr = process.communicate(timeout=300)
    said = lines(stderr)
    if fault != "kill9" and (process.returncode != 128 + number or len(said) != 1):
        return False, f"exit {process.returncode}, {len(said)} lines: {said[-1:]}"
    before = episodes(run_dir)
    if (run_dir / "checkpoint.pt").exists():
        resumed = finish(TRAIN, [*args, f"resume={run_dir}"])
    else:  # killed before its first checkpoint
        resumed = finish(TRAIN, [*args, f"hydra.run.dir={run_dir}", "overwrite=true"])
    after = episodes(run_dir)
    if resumed.returncode != 0:
        return False, f"resume: exit {resumed.returncode}: {lines(resumed.stderr)[-1:]}"
    kept = after[: len(before)] == before or fault == "kill9"  # kill -9: past its checkpoint
    ended = after == reference if reference is not None else len(after) == EPISODES
    stopped = f"killed after {len(before)} episodes" if fault == "kill9" else said[0]
    outcome = f"as uninterrupted={ended}" if reference is not None else f"at its budget={ended}"
    return kept and ended, f"{stopped[:90]} -> resumed to {len(after)} episodes, {outcome}"


def transfer_fault(fault: str, work: Path, rng) -> tuple[bool, str]:
    run_dir = work / f"transfer-{fault}"
    args = ["tasks=2", *TINY, "episodes=12"]
    process = start(TRANSFER, [*args, f"hydra.run.dir={run_dir}"])
    if fault == "kill9":
        target = rng.randint(1, 10)
        wait_until(lambda: len(episodes(run_dir / "task0")) >= target)
        time.sleep(rng.uniform(0.0, 0.5))
        process.send_signal(signal.SIGKILL)
    else:
        wait_until(lambda: len(episodes(run_dir / "task0")) >= 4)
        os.killpg(process.pid, signal.SIGINT)
    _, stderr = process.communicate(timeout=300)
    said = lines(stderr)
    if fault != "kill9" and (process.returncode != 130 or len(said) != 1):
        return False, f"exit {process.returncode}, {len(said)} lines: {said[-1:]}"
    if (run_dir / "transfer_run.json").exists() or list(run_dir.glob("task*/checkpoint.pt")):
        resumed = finish(TRANSFER, [*args, f"resume={run_dir}"])
    else:
        resumed = finish(TRANSFER, [*args, f"hydra.run.dir={run_dir}", "overwrite=true"])
    ok = resumed.returncode == 0 and (run_dir / "transfer.json").exists()
    return ok, f"{(said or ['killed'])[0][:90]} -> resume exit {resumed.returncode}"


def seed_of(run_dir: Path) -> int:
    return int(yaml.safe_load((run_dir / "config.yaml").read_text())["seed"])


def sweep_fault(work: Path) -> tuple[bool, str]:
    sweep_dir = work / "sweep"
    args = ["-m", "hydra/launcher=joblib", f"hydra.sweep.dir={sweep_dir}", "seed=0,1,2,3"]
    process = start(TRAIN, [*args, *TINY, f"episodes={EPISODES}"])
    wait_until(lambda: any(len(episodes(d)) >= 4 for d in sweep_dir.glob("*") if d.is_dir()))
    os.killpg(process.pid, signal.SIGINT)
    _, stderr = process.communicate(timeout=300)
    said = lines(stderr)
    stopped = [d for d in sweep_dir.glob("*") if (d / "checkpoint.pt").exists()]
    resumed = [  # each job with its own seed
        finish(TRAIN, [*TINY, f"episodes={EPISODES}", f"seed={seed_of(d)}", f"resume={d}"])
        for d in stopped
    ]
    ok = process.returncode == 130 and all(r.returncode == 0 for r in resumed) and stopped
    return bool(ok), f"exit {process.returncode}, {len(said)} lines, {len(stopped)} jobs resumed"


def bad_inputs(work: Path) -> dict[str, int]:
    """Each bad input to the train recipe, run as a user runs it: one line, a traceback, or
    accepted (a one-episode run)."""
    counts = {"one line": 0, "traceback": 0, "accepted": 0}
    for number, text in enumerate(BAD_INPUTS):
        run_dir = work / f"input{number}"
        result = subprocess.run(
            [sys.executable, TRAIN, *TINY, "episodes=1", *text.split(), f"hydra.run.dir={run_dir}"],
            env=ENV,
            cwd=work,
            capture_output=True,
            text=True,
            timeout=300,
        )
        said = lines(result.stderr)
        if result.returncode == 2 and len(said) == 1:
            counts["one line"] += 1
        elif "Traceback" in result.stderr:
            counts["traceback"] += 1
            print(f"  traceback: {text}", flush=True)
        else:
            counts["accepted"] += 1
            print(f"  accepted (exit {result.returncode}): {text}", flush=True)
    return counts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kinds", default="single,multisync,multiasync")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-inputs", action="store_true", help="skip the bad inputs")
    args = parser.parse_args()
    rng = random.Random(args.seed)
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        faults = ["sigint-group", "sigterm-main", "sigint-importing", "sigint-building", "kill9"]
        for kind in args.kinds.split(","):
            reference = None
            if kind in EXACT_KINDS:
                reference_dir = work / f"{kind}-reference"
                run_args = [f"collector.kind={kind}", *TINY, f"episodes={EPISODES}"]
                done = finish(TRAIN, [*run_args, f"hydra.run.dir={reference_dir}"])
                assert done.returncode == 0, done.stderr[-2000:]
                reference = episodes(reference_dir)
            for fault in faults:
                results.append((f"{kind} {fault}", *train_fault(kind, fault, work, reference, rng)))
                print(f"{results[-1][0]}: {'ok' if results[-1][1] else 'LOST'} {results[-1][2]}")
        for fault in ("sigint-group", "kill9"):
            results.append((f"transfer {fault}", *transfer_fault(fault, work, rng)))
            print(f"{results[-1][0]}: {'ok' if results[-1][1] else 'LOST'} {results[-1][2]}")
        results.append(("joblib sweep sigint-group", *sweep_fault(work)))
        print(f"{results[-1][0]}: {'ok' if results[-1][1] else 'LOST'} {results[-1][2]}")
        survived = sum(ok for _, ok, _ in results)
        print(json.dumps({"faults": len(results), "survived": survived}))
        if not args.no_inputs:
            print(json.dumps({"bad inputs": len(BAD_INPUTS), **bad_inputs(work)}))
    sys.exit(0 if survived == len(results) else 1)


if __name__ == "__main__":
    main()
