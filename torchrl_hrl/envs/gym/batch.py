"""Gymnasium envs batched into one TorchRL env, in this process."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import gymnasium as gym
import torch
from torchrl.envs import EnvBase, GymWrapper


def batched_gym_env(
    makers: Sequence[Callable[[], gym.Env]], *, device: torch.device | str = "cpu"
) -> EnvBase:
    """``len(makers)`` gymnasium envs as one TorchRL env of batch size ``[len(makers)]``.

    A gymnasium ``SyncVectorEnv`` with auto-reset disabled under TorchRL's ``GymWrapper``:
    TorchRL resets the finished envs through ``_reset``, as for its own envs, so a finished
    step's ``("next", ...)`` holds its final observation (gymnasium's auto-reset would put the
    next episode's first one there). Discrete actions and observations are int64 indices
    (``categorical_action_encoding``). In one process because small envs step in tens of
    microseconds, less than shipping a step to another process costs (measured for MiniGrid
    in :func:`~torchrl_hrl.envs.minigrid.env.make_minigrid_env`).
    """
    if not makers:
        raise ValueError("batched_gym_env needs at least one env maker")
    vector = gym.vector.SyncVectorEnv(
        list(makers), autoreset_mode=gym.vector.AutoresetMode.DISABLED
    )
    return GymWrapper(vector, categorical_action_encoding=True, device=device)
