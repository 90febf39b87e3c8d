"""Env families: Key-Door-Treasure (:mod:`torchrl_hrl.envs.kdt`), MiniGrid
(:mod:`torchrl_hrl.envs.minigrid`) and any gymnasium env (:mod:`torchrl_hrl.envs.gym`), and the
one transform a multi-process collector needs of every family (:class:`EnvRowIndex`)."""

from torchrl_hrl.envs.env_row_index import EnvRowIndex

__all__ = ["EnvRowIndex"]
