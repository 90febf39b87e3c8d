"""Checks of a run against this machine, before anything is built or written.

The config dataclasses check values on their own; what they cannot know is whether this machine
has the device, the logger's package and the memory the run needs, how many regions the
compression cuts the grid into (the option capacity must hold one exploration option per
region), or whether the run would reach its first episode in minutes on this machine's cores
(:func:`estimate_time`). :func:`check_machine` answers those from the config alone, in well
under a second, so the recipe can refuse a run with one line before its run directory is
touched.
"""

from __future__ import annotations

import importlib.util
import math
import os
from dataclasses import dataclass
from pathlib import Path

import torch

from torchrl_hrl.compression.base import StateCompression
from torchrl_hrl.experiment.build import make_compression, task_shape, worker_in_features
from torchrl_hrl.experiment.config import TrainConfig
from torchrl_hrl.experiment.scalar_logger import BACKEND_PACKAGES
from torchrl_hrl.experiment.warmup import needs_warm_up

#: Resident memory of the Python process with torch and torchrl loaded, before any run state.
BASE_BYTES = 400 * 2**20
#: Peak resident memory of a run over :data:`BASE_BYTES`, as a multiple of its fixed-size tables
#: and parameters: gradients, Adam's two moments, the manager's per-batch copies and the
#: checkpoint's copy of everything. Measured peaks after three batches on 2 cores, connected
#: compression, 16 grids (docs/RELIABILITY.md): 32x32 33 MB, 64x64 207 MB, 96x96 695 MB, i.e.
#: 3.2-3.8x the tables; 4 covers them.
PEAK_FACTOR = 4.0


@dataclass(frozen=True)
class MemoryEstimate:
    """The run's fixed-size tables in bytes, and the peak they imply."""

    q_table: int  # the manager's float32 [stages, regions, capacity]
    option_tables: int  # the registry's availability mask and navigation ids
    workers: int  # float32 parameters of every option's policy and value networks
    processes: int = 0  # a multi-process collector's workers

    @property
    def peak(self) -> int:
        """The learner's peak, and each collector worker's: a process of its own (373 MB
        resident each at 8x8, measured) holding its own copy of the tables and weights."""
        tables = self.q_table + self.option_tables + self.workers
        return (1 + self.processes) * BASE_BYTES + int((PEAK_FACTOR + self.processes) * tables)


def estimate_memory(config: TrainConfig, compression: StateCompression) -> MemoryEstimate:
    """Bytes of what grows with the grid: the tables are regions x capacity, and the capacity
    grows with the regions, so a grid twice as wide needs about sixteen times as much."""
    num_regions, cells = compression.num_regions, compression.cells_per_region
    task = task_shape(config)
    stages, actions = task.num_stages, task.num_actions
    capacity = config.manager.option_capacity(num_regions, stages)
    worker = config.worker
    # the one-hot input's width, or the mlp encoder's features
    inputs = worker_in_features(config) or cells + (stages if worker.use_stage else 0)
    hidden = worker.hidden
    trunk = inputs * hidden + hidden + (worker.trunk_layers - 1) * (hidden * hidden + hidden)
    head_hidden = (worker.head_layers - 1) * (hidden * hidden + hidden)
    # a policy head over the actions and a value head; the separate architecture's count, an
    # upper bound of the multi-head one (which shares the trunk)
    per_option = 2 * (trunk + head_hidden) + hidden * actions + actions + hidden + 1
    return MemoryEstimate(
        q_table=4 * stages * num_regions * capacity,
        option_tables=stages * num_regions * capacity + 8 * num_regions * num_regions,
        # every option's layers: the most a run holds (it stores the registered options' only)
        workers=4 * per_option * capacity,
        processes=0 if config.collector.kind == "single" else config.collector.workers,
    )


# The time estimate's costs, fitted to runs on the 2-core development machine (AMD EPYC, one torch
# thread; benchmarks/preflight_costs.py prints them next to the estimate, and docs/RELIABILITY.md
# has the table). Another machine differs: the threshold, preflight.first_episode_s, is generous
# and can be raised or switched off.
#: CPU seconds a collector worker takes to start (a process that imports torch, torchrl and this
#: package, then builds its env stack): 2 workers started in 3.7 s, 8 in 15.8 s on 2 cores.
WORKER_START_CPU_S = 4.0
#: Seconds per entry of the option tables (stages x regions x capacity) to build them and the
#: compression: 0.9 s at env.size=96 (20M entries), 2.3 s at 128 (63M), 12.1 s at 200 (375M).
TABLE_BUILD_S = 3.5e-8
#: Seconds of a batch per grid step that grow with neither the networks nor the tables (the
#: env, compression and policy calls, the updates' fixed costs): 0.036 s for 16 grids x 4 steps
#: (8x8), 0.049 s for 32 x 4 (32x32).
GRID_STEP_S = 4e-4
#: Seconds per stored worker parameter and optimiser step (Adam over every stored layer, the
#: gradient written, zeroed and clipped): a batch (six steps) at 8x8 took 0.11 s with
#: worker.hidden=4096 (7.8M parameters), 0.63 s with 16384 (31M), 3.46 s with 100000 (191M).
PARAM_STEP_S = 3e-9
#: Seconds per entry of the option tables and batch (the manager's update and copies): a batch
#: took 0.35 s at env.size=96, 1.1 s at 128 and 7.1 s at 200, of which the tables' share grows
#: faster than their size; fitted to the largest, so smaller grids are overestimated.
TABLE_ENTRY_S = 1.6e-8
#: Seconds per collector worker and weight sync: 0.080 s a batch with 8 workers, 0.039 s with 2.
WORKER_SYNC_S = 5e-3


@dataclass(frozen=True)
class TimeEstimate:
    """Seconds until a run's first episode ends, at the latest: its start (building the tables;
    a multi-process collector's workers) and the batches until ``env.max_steps`` truncates it."""

    start_s: float
    batch_s: float
    batches: int

    @property
    def first_episode_s(self) -> float:
        return self.start_s + self.batches * self.batch_s


def estimate_time(config: TrainConfig, compression: StateCompression | None = None) -> TimeEstimate:
    """The hierarchy's :class:`TimeEstimate` on this machine, from the costs above: the tables'
    build and the workers' start against the cores, then per batch the grid steps, every
    option's stored parameters times the optimiser steps, the option tables and the syncs."""
    compression = make_compression(config) if compression is None else compression
    memory = estimate_memory(config, compression)
    workers = 0 if config.collector.kind == "single" else config.collector.workers
    table_entries = memory.q_table // 4  # float32 [stages, regions, capacity]
    # each core starts one worker at a time
    start_s = TABLE_BUILD_S * table_entries + WORKER_START_CPU_S * math.ceil(
        workers / (os.cpu_count() or 1)
    )
    steps = config.collector.steps_per_batch
    optimiser_steps = 1 + config.loss.sil_updates + config.loss.critic_updates
    syncs = steps // config.collector.discovery_steps  # one per collected part
    batch_s = (
        GRID_STEP_S * config.env.num_envs * steps
        # every option's layers: what a multi-process run stores, and a one-process run once
        # it has discovered them all
        + PARAM_STEP_S * memory.workers / 4 * optimiser_steps
        + TABLE_ENTRY_S * table_entries
        + WORKER_SYNC_S * workers * syncs
    )
    return TimeEstimate(
        start_s=start_s, batch_s=batch_s, batches=math.ceil(config.env.max_steps / steps)
    )


def available_memory() -> int:
    """Bytes this machine can still give a process (``MemAvailable`` where Linux reports it)."""
    meminfo = Path("/proc/meminfo")
    if meminfo.is_file():
        for line in meminfo.read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def check_machine(config: TrainConfig) -> None:
    """Raise ``ValueError`` naming the config key when this machine cannot run ``config``: its
    device, its logger's package, then what the env family
    (:meth:`~torchrl_hrl.envs.family.EnvConfig.preflight`) and the agent kind
    (:meth:`~torchrl_hrl.experiment.agents.AgentConfig.preflight`) check."""
    device = torch.device(config.device)
    if device.type == "cuda":
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        index = device.index or 0
        if index >= count:
            raise ValueError(
                f"device={config.device!r} but this machine has {count} CUDA device(s) "
                "(allowed: 'cpu'" + "".join(f", 'cuda:{i}'" for i in range(count)) + ")"
            )
    package = BACKEND_PACKAGES.get(config.logger.backend)
    if package is not None and importlib.util.find_spec(package) is None:
        raise ValueError(
            f"logger.backend={config.logger.backend!r} needs the {package!r} package, which is "
            f"not installed (pip install {package}, or logger.backend=csv or none)"
        )
    config.env.preflight(seed=config.seed, device=config.device)
    config.agent.preflight(config)


def check_tables(config: TrainConfig) -> None:
    """The hierarchy's tables on this machine: the option capacity holds one exploration option
    per region of the compression, and their memory fits (not known before the warm-up of a
    fitted compression: then nothing is checked)."""
    if needs_warm_up(config):  # the regions are not known before the warm-up fits them
        return
    compression = make_compression(config)
    num_regions = compression.num_regions
    capacity = config.manager.option_capacity(num_regions, task_shape(config).num_stages)
    if capacity < num_regions:
        raise ValueError(
            f"manager.capacity must be >= {num_regions} (one exploration option per region of "
            f"this compression) or null, got {capacity}"
        )
    estimate, free = estimate_memory(config, compression), available_memory()
    if estimate.peak > free:
        raise ValueError(
            f"{config.env.describe_size()} ({num_regions} regions, {capacity} options) needs "
            f"about {estimate.peak / 2**30:.1f} GiB of memory (Q-table "
            f"{estimate.q_table / 2**30:.1f} GiB"
            + (f", {estimate.processes} collector.workers" if estimate.processes else "")
            + f") but this machine has {free / 2**30:.1f} GiB available: use a smaller grid, a "
            "larger env.region_size" + (" or fewer workers" if estimate.processes else "")
        )
    check_time(config, compression)


def check_time(config: TrainConfig, compression: StateCompression) -> None:
    """``ValueError`` when the run's first episode is estimated to end later than
    ``preflight.first_episode_s`` after its start (:func:`estimate_time`), with the estimate's
    parts and the key that lets the run through."""
    limit = config.preflight.first_episode_s
    if limit is None:
        return
    time = estimate_time(config, compression)
    if time.first_episode_s <= limit:
        return
    workers = "" if config.collector.kind == "single" else f"{config.collector.workers} "
    raise ValueError(
        f"{config.env.describe_size()}, worker.hidden={config.worker.hidden} and "
        f"{workers or 'no '}collector workers on {os.cpu_count()} cores: the first episode "
        f"would end about {time.first_episode_s:.0f} s after the start (start {time.start_s:.0f}"
        f" s, then up to {time.batches} batches of {time.batch_s:.2f} s until "
        f"env.max_steps={config.env.max_steps}), past preflight.first_episode_s={limit:g}: use "
        "a smaller grid or network or fewer workers, or raise preflight.first_episode_s (null: "
        "no time estimate) on a faster machine"
    )
