"""The warm-up of a fitted compression: random walks, then regions fitted on what they saw.

The compression fixes the number of regions, which sizes the option registry, the Q-table and
the networks, so ``env.compression=kmeans|graph`` is fitted before the learner is built: every
one of the run's ``num_envs`` grids takes ``env.warmup_steps`` uniformly random actions in the
bare env (the layout of the run's seed; on Key-Door-Treasure a random stream of its own), the
visited cells and the moves between them are fitted, and the partition is frozen into the
config's ``env.regions``. The walk's env steps and the episodes that ended in it are the run's
first (:class:`HRLTrainer` logs them before the learner's, and ``summary.json`` records the
warm-up under ``"warmup"``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import torch
from tensordict import TensorDictBase

from torchrl_hrl import keys
from torchrl_hrl.compression.fitted import GridWalk, RegionTableCompression, gap_cells
from torchrl_hrl.experiment.build import grid_size, make_base_env
from torchrl_hrl.experiment.config import TrainConfig

#: The Key-Door-Treasure random stream of the warm-up's grids (collector workers use streams
#: 0 .. workers - 1), and the offset of its action seed from the run's seed.
WARMUP_STREAM = 4099


def needs_warm_up(config: TrainConfig) -> bool:
    """A hierarchy whose compression is fitted and not given (``env.regions`` empty)."""
    return config.agent.uses_options and config.env.fitted and not config.env.regions


def with_saved_regions(config: TrainConfig, saved: dict) -> TrainConfig:
    """``config`` with the fitted partition of a checkpoint's config ``saved`` (a resume
    reloads it) when ``config`` gives none; otherwise ``config`` unchanged (a different
    partition is then refused by the resume rules, as any change of ``env`` is)."""
    regions = saved.get("env", {}).get("regions", [])
    if not config.env.fitted or config.env.regions or not regions:
        return config
    return replace(config, env=replace(config.env, regions=list(regions)))


@dataclass(frozen=True)
class WarmUp:
    """A finished warm-up: the run's config with the fitted ``env.regions``, the walk (its
    ``[num_envs, warmup_steps]`` rollout, whose finished episodes the trainer logs) and the
    time it took."""

    config: TrainConfig
    rollout: TensorDictBase
    walk: GridWalk
    compression: RegionTableCompression
    wall_s: float

    def record(self) -> dict:
        """The ``"warmup"`` entry of ``summary.json`` and of the checkpoint."""
        return {
            "env_steps": self.rollout.numel(),
            "steps_per_grid": self.rollout.shape[-1],
            "episodes": int(self.rollout.get(("next", keys.DONE)).sum()),
            "cells_visited": int((self.walk.visits > 0).sum()),
            "cells": int(self.walk.passable.sum()),
            "regions": self.compression.num_regions,
            "largest_region": self.compression.largest_region,
            "wall_s": round(self.wall_s, 3),
        }


def layout_masks(config: TrainConfig, base) -> tuple[torch.Tensor, torch.Tensor]:
    """``(passable, doorways)`` bool ``[height, width]`` of the run's layout: the cells that
    are not walls, and the cells that are regions of their own: every one-cell gap in a wall
    (:func:`~torchrl_hrl.compression.fitted.gap_cells`: Key-Door-Treasure's door,
    FourRooms' hallways) and the family's doors (MiniGrid's;
    :meth:`~torchrl_hrl.envs.family.GridEnvConfig.layout_masks`). A region then never reaches
    through a doorway into the next room."""
    passable, doors = config.env.layout_masks(base, seed=config.seed)
    return passable, doors | gap_cells(passable)


def walk_of(rollout: TensorDictBase, passable: torch.Tensor) -> GridWalk:
    """The cells and moves of a ``[B, T]`` rollout that observes ``position``."""
    height, width = passable.shape
    here = rollout.get(keys.POSITION).reshape(-1, 2).long().cpu()
    there = rollout.get(("next", keys.POSITION)).reshape(-1, 2).long().cpu()
    cell_here = here[:, 1] * width + here[:, 0]
    cell_there = there[:, 1] * width + there[:, 0]
    visits = torch.bincount(torch.cat((cell_here, cell_there)), minlength=height * width)
    moved = cell_here != cell_there
    return GridWalk(
        passable=passable,
        visits=visits.view(height, width),
        moves=torch.stack((cell_here[moved], cell_there[moved]), dim=-1),
    )


def fit_compression(
    config: TrainConfig, walk: GridWalk, doorways: torch.Tensor | None
) -> RegionTableCompression:
    """The compression ``config.env`` asks for, fitted on ``walk`` and seeded from the run's
    seed."""
    from torchrl_hrl.compression.graph import TransitionGraphCompression
    from torchrl_hrl.compression.kmeans import KMeansCompression

    env_cfg, with_direction = config.env, config.env.with_direction
    if env_cfg.compression == "kmeans":
        visited = int((walk.visits > 0).sum())
        k = env_cfg.kmeans_k or math.ceil(visited / env_cfg.region_cells)
        return KMeansCompression.fit(
            walk, k=k, seed=config.seed, doorways=doorways, with_direction=with_direction
        )
    return TransitionGraphCompression.fit(
        walk,
        target_size=env_cfg.region_cells,
        seed=config.seed,
        doorways=doorways,
        with_direction=with_direction,
    )


def warm_up(config: TrainConfig) -> WarmUp:
    """Walk, fit and freeze ``config``'s compression (deterministic on CPU for a seed: the
    actions come from a generator of their own, the run's torch stream is left as it was)."""
    if not config.env.fitted:
        raise ValueError(
            f"env.compression={config.env.compression} is not fitted: it needs no warm-up"
        )
    start = time.perf_counter()
    base = make_base_env(config, num_envs=config.env.num_envs, stream=WARMUP_STREAM)
    width, height = grid_size(config)
    passable, doorways = layout_masks(config, base)
    if tuple(passable.shape) != (height, width):
        raise ValueError(f"the layout is {tuple(passable.shape)}, expected {(height, width)}")
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(config.seed + WARMUP_STREAM)
        rollout = base.rollout(config.env.warmup_steps, break_when_any_done=False)
    base.close()
    walk = walk_of(rollout, passable)
    compression = fit_compression(config, walk, doorways)
    regions = compression.table.flatten().tolist()
    fitted = replace(config, env=replace(config.env, regions=regions))
    return WarmUp(fitted, rollout, walk, compression, time.perf_counter() - start)
