"""Frames per second of 16 MiniGrid grids under each way TorchRL can batch them.

``make_minigrid_env`` has to pick one; this measures them on MiniGrid-DoorKey-8x8-v0 (state
observations of ``MiniGridStateObservation``, per-run layouts) under uniformly random actions,
as ``env.rollout(steps, break_when_any_done=False)`` frames per second, which includes TorchRL's
auto-resets. The median of 5 rollouts after one warm-up, on one torch thread. Rows:

* ``SerialEnv``: 16 single-grid ``GymWrapper`` envs stepped one after another in this process;
* ``ParallelEnv`` with 2 workers of 8 grids each, as a ``SerialEnv`` or a ``SyncVectorEnv``;
* gymnasium's ``SyncVectorEnv`` (one process) or ``AsyncVectorEnv`` (a process per grid) under
  ``GymWrapper``, auto-reset disabled so that TorchRL resets through ``_reset``;
* ``GymEnv(id, num_envs=16)``: TorchRL's own route, an ``AsyncVectorEnv`` with gymnasium's
  next-step auto-reset behind a ``VecGymEnvTransform`` (all 16 grids share one seed here);
* the same ``SyncVectorEnv`` keeping MiniGrid's image (``drop_image=False``), and the bare
  gymnasium ``SyncVectorEnv`` loop without TorchRL, for scale.

    python benchmarks/minigrid_parallel.py [--quick] [--num-envs 16] [--env-id ID]
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from functools import partial

import gymnasium as gym
import numpy as np
import torch
from env_throughput import median_rate
from machine_info import describe_machine
from torchrl.envs import EnvBase, GymEnv, GymWrapper, ParallelEnv, SerialEnv

from torchrl_hrl.envs.minigrid.env import layout_seeds, make_minigrid_env, make_minigrid_gym

ENV_ID = "MiniGrid-DoorKey-8x8-v0"
NUM_ENVS = 16
WORKERS = 2
REPEATS = 5
# the GymEnv row needs a registered id, in this process and in the workers that import this file
BENCH_ID = "torchrl_hrl_bench/MiniGridState-v0"
gym.register(BENCH_ID, entry_point="torchrl_hrl.envs.minigrid.env:make_minigrid_gym")
DISABLED = gym.vector.AutoresetMode.DISABLED


def single(env_id: str, seed: int) -> EnvBase:
    return GymWrapper(make_minigrid_gym(env_id, seed=seed), categorical_action_encoding=True)


def vector(env_id: str, seeds: list[int], cls: type, drop_image: bool = True) -> EnvBase:
    makers = [partial(make_minigrid_gym, env_id, seed=s, drop_image=drop_image) for s in seeds]
    return GymWrapper(cls(makers, autoreset_mode=DISABLED), categorical_action_encoding=True)


def serial(env_id: str, seeds: list[int]) -> EnvBase:
    return SerialEnv(len(seeds), [partial(single, env_id, s) for s in seeds])


def parallel(env_id: str, seeds: list[int], inner: Callable[[str, list[int]], EnvBase]) -> EnvBase:
    chunks = np.array_split(np.array(seeds), WORKERS)
    makers = [partial(inner, env_id, [int(s) for s in chunk]) for chunk in chunks]
    return ParallelEnv(WORKERS, makers)


def torchrl_gym_env(env_id: str, seeds: list[int]) -> EnvBase:
    return GymEnv(
        BENCH_ID, num_envs=len(seeds), categorical_action_encoding=True, env_id=env_id, seed=0
    )


def torchrl_rate(make: Callable[[], EnvBase], steps: int, repeats: int, batch: int) -> float:
    env = make()

    def run() -> int:
        env.rollout(steps, break_when_any_done=False)
        return steps * batch

    try:
        run()  # warm-up
        return median_rate(run, repeats)
    finally:
        env.close()


def bare_gym_rate(env_id: str, seeds: list[int], steps: int, repeats: int) -> float:
    """The gymnasium vector env alone, resetting finished grids with a mask as TorchRL does."""
    makers = [partial(make_minigrid_gym, env_id, seed=s) for s in seeds]
    env = gym.vector.SyncVectorEnv(makers, autoreset_mode=DISABLED)
    env.reset()
    rng = np.random.default_rng(0)
    actions = rng.integers(env.single_action_space.n, size=(steps, len(seeds)))

    def run() -> int:
        for action in actions:
            _, _, terminated, truncated, _ = env.step(action)
            done = terminated | truncated
            if done.any():
                env.reset(options={"reset_mask": done})
        return steps * len(seeds)

    run()
    rate = median_rate(run, repeats)
    env.close()
    return rate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a few seconds: fewer steps")
    parser.add_argument("--num-envs", type=int, default=NUM_ENVS)
    parser.add_argument("--env-id", default=ENV_ID)
    args = parser.parse_args()
    torch.set_num_threads(1)
    steps, repeats = (20, 3) if args.quick else (200, REPEATS)
    env_id, n = args.env_id, args.num_envs
    seeds = layout_seeds(0, n)
    sync, async_ = gym.vector.SyncVectorEnv, gym.vector.AsyncVectorEnv
    rows: list[tuple[str, Callable[[], EnvBase]]] = [
        (f"`SerialEnv` of {n} `GymWrapper`", partial(serial, env_id, seeds)),
        (
            f"`ParallelEnv` {WORKERS} workers x `SerialEnv` {n // WORKERS}",
            partial(parallel, env_id, seeds, serial),
        ),
        (
            f"`ParallelEnv` {WORKERS} workers x `SyncVectorEnv` {n // WORKERS}",
            partial(parallel, env_id, seeds, partial(vector, cls=sync)),
        ),
        (
            f"`SyncVectorEnv` {n} (`make_minigrid_env`)",
            partial(make_minigrid_env, env_id, num_envs=n, seed=0),
        ),
        (
            f"`SyncVectorEnv` {n}, MiniGrid image kept",
            partial(vector, env_id, seeds, sync, drop_image=False),
        ),
        (f"`AsyncVectorEnv` {n} (a process per grid)", partial(vector, env_id, seeds, async_)),
        (
            f"`GymEnv(id, num_envs={n})` (next-step auto-reset)",
            partial(torchrl_gym_env, env_id, seeds),
        ),
    ]
    print(describe_machine())
    print(f"{env_id}, {n} grids, `env.rollout({steps})` frames/s, median of {repeats} runs")
    print()
    print("| batching | frames/s |")
    print("|---|---:|")
    for name, make in rows:
        print(f"| {name} | {torchrl_rate(make, steps, repeats, n):,.0f} |", flush=True)
    bare = bare_gym_rate(env_id, seeds, steps, repeats)
    print(f"| bare gymnasium `SyncVectorEnv` {n} loop, no TorchRL | {bare:,.0f} |")


if __name__ == "__main__":
    main()
