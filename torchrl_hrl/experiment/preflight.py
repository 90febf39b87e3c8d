"""Checks of a run against this machine, before anything is built or written.

The config dataclasses check values on their own; what they cannot know is whether this machine
has the device, the logger's package and the memory the run needs, or how many regions the
compression cuts the grid into (the option capacity must hold one exploration option per
region). :func:`check_machine` answers those from the config alone, in well under a second, so
the recipe can refuse a run with one line before its run directory is touched.
"""

from __future__ import annotations

import importlib.util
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

    @property
    def peak(self) -> int:
        return BASE_BYTES + int(PEAK_FACTOR * (self.q_table + self.option_tables + self.workers))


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
            f"{estimate.q_table / 2**30:.1f} GiB) but this machine has {free / 2**30:.1f} GiB "
            "available: use a smaller grid or a larger env.region_size"
        )
