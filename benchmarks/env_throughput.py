"""Frames per second of the Key-Door-Treasure env: batched rules, TorchRL step, rollout, gymnasium.

For B = 1, 64, 256, 1024, 4096 and sizes 8 and 16, on one torch thread, the median of 5 runs of
three ways of stepping the batched env with uniformly random actions:

* ``dynamics.step``: the tensor rules alone (what a fused training loop would call);
* ``env.step``: the raw batched TorchRL step (spec handling, tensordict in and out), the grids
  that finished reset through the ``_reset`` mask before their next step, as a collector does
  (stepping a finished grid is an error);
* ``env.rollout``: ``EnvBase.rollout`` with its random policy, ``step_mdp`` and auto-resets.

Then the single-grid gymnasium env's steps per second and stock MiniGrid DoorKey's (``minigrid``
is a dependency) for comparison. Prints Markdown.

    python benchmarks/env_throughput.py [--quick] [--batch-sizes 4096] [--sizes 8]
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import gymnasium as gym
import numpy as np
import torch
from machine_info import describe_machine

from torchrl_hrl.envs.kdt import KeyDoorTreasureEnv, KeyDoorTreasureGymEnv

BATCH_SIZES = (1, 64, 256, 1024, 4096)
SIZES = (8, 16)
REPEATS = 5


def median_rate(run: Callable[[], int], repeats: int) -> float:
    """Median over ``repeats`` calls of (frames returned by ``run``) / (seconds it took)."""
    rates = []
    for _ in range(repeats):
        start = time.perf_counter()
        frames = run()
        rates.append(frames / (time.perf_counter() - start))
    return statistics.median(rates)


def batched_rates(size: int, batch: int, steps: int, repeats: int) -> dict[str, float]:
    env = KeyDoorTreasureEnv(size=size, batch_size=(batch,), seed=0)
    generator = torch.Generator().manual_seed(0)
    actions = torch.randint(env.config.num_actions, (steps, batch), generator=generator)
    td = env.reset()

    def rules() -> int:
        for action in actions:
            env.dynamics.step(action)
        return steps * batch

    def env_step() -> int:
        for action in actions:
            td["action"] = action
            done = env.step(td).get(("next", "done"))
            if bool(done.any()):
                td["_reset"] = done
                env.reset(td)
                td.pop("_reset", None)  # EnvBase.reset may have taken it
        return steps * batch

    def rollout() -> int:
        env.rollout(steps, break_when_any_done=False)
        return steps * batch

    rates = {}
    for name, run in (("rules", rules), ("step", env_step), ("rollout", rollout)):
        env.reset()  # the rules column leaves its grids long past their episodes' end
        run()  # warm-up
        env.reset()
        rates[name] = median_rate(run, repeats)
    return rates


def gym_rate(env: gym.Env, steps: int, repeats: int) -> float:
    """Steps per second of a gymnasium env under uniformly random actions, resetting at the end."""
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = rng.integers(env.action_space.n, size=steps)

    def run() -> int:
        for action in actions:
            _, _, terminated, truncated, _ = env.step(int(action))
            if terminated or truncated:
                env.reset()
        return steps

    run()
    return median_rate(run, repeats)


def gym_envs(sizes: tuple[int, ...]) -> list[tuple[str, Callable[[], gym.Env]]]:
    """Single-grid envs to compare: ours, and MiniGrid DoorKey when it is installed."""
    envs = [
        (f"KeyDoorTreasureGymEnv {s}x{s}", lambda s=s: KeyDoorTreasureGymEnv(size=s)) for s in sizes
    ]
    try:
        import minigrid  # noqa: F401  (registers the MiniGrid ids)
    except ImportError:
        return envs
    for s in sizes:
        envs.append(
            (f"MiniGrid-DoorKey-{s}x{s}-v0", lambda s=s: gym.make(f"MiniGrid-DoorKey-{s}x{s}-v0"))
        )
    return envs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a few seconds: B = 1, 64; size 8")
    parser.add_argument("--batch-sizes", type=int, nargs="+", help=f"default {BATCH_SIZES}")
    parser.add_argument("--sizes", type=int, nargs="+", help=f"default {SIZES}")
    args = parser.parse_args()
    torch.set_num_threads(1)
    batch_sizes, sizes = ((1, 64), (8,)) if args.quick else (BATCH_SIZES, SIZES)
    batch_sizes, sizes = tuple(args.batch_sizes or batch_sizes), tuple(args.sizes or sizes)
    steps, gym_steps, repeats = (20, 200, 3) if args.quick else (200, 2000, REPEATS)

    print(describe_machine())
    print(f"median of {repeats} runs")
    print()
    print("| size | B | rules (`dynamics.step`) fps | raw `env.step` fps | `env.rollout` fps |")
    print("|---:|---:|---:|---:|---:|")
    for size in sizes:
        for batch in batch_sizes:
            rates = batched_rates(size, batch, steps, repeats)
            print(
                f"| {size} | {batch} | {rates['rules']:,.0f} | {rates['step']:,.0f} "
                f"| {rates['rollout']:,.0f} |"
            )
    print()
    print("| single-grid gymnasium env | steps/s |")
    print("|---|---:|")
    for name, make in gym_envs(sizes):
        print(f"| {name} | {gym_rate(make(), gym_steps, repeats):,.0f} |")


if __name__ == "__main__":
    main()
