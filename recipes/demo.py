"""Random-policy rollout of the batched Key-Door-Treasure env: a picture and measured frames/s."""

from __future__ import annotations

import argparse
import time

import torch

from torchrl_hrl.envs.kdt import KeyDoorTreasureEnv


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--size", type=int, default=8, help="grid side, walls included")
    parser.add_argument("--batch", type=int, default=1024, help="grids stepped at once")
    parser.add_argument("--steps", type=int, default=200, help="steps per rollout")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    env = KeyDoorTreasureEnv(size=args.size, batch_size=(args.batch,), seed=args.seed)
    print(env.render(0))
    print(f"optimal steps of grid 0: {int(env.optimal_steps()[0])}")
    env.rollout(10, break_when_any_done=False)  # warm-up
    start = time.perf_counter()
    rollout = env.rollout(args.steps, break_when_any_done=False)
    elapsed = time.perf_counter() - start
    frames = args.batch * args.steps
    returns = rollout["next", "reward"].sum(dim=(1, 2))
    print(
        f"{frames} frames in {elapsed:.3f} s: {frames / elapsed:,.0f} frames/s "
        f"(B={args.batch}, {args.size}x{args.size}, one torch thread); "
        f"mean reward per grid {returns.mean():.3f}"
    )


if __name__ == "__main__":
    main()
