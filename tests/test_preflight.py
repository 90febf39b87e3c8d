"""The machine checks before a run: memory estimate and its refusal, the option capacity."""

from __future__ import annotations

import pytest

from torchrl_hrl.experiment import (
    KDTEnvConfig,
    ManagerConfig,
    TrainConfig,
    preflight,
)
from torchrl_hrl.experiment.build import make_compression


def test_the_estimate_grows_with_the_fourth_power_of_the_grid_side():
    small, large = (TrainConfig(env=KDTEnvConfig(size=s)) for s in (32, 64))
    tables = [preflight.estimate_memory(c, make_compression(c)).q_table for c in (small, large)]
    assert 14 < tables[1] / tables[0] < 18  # regions x capacity, both ~ size^2


def test_a_run_beyond_the_available_memory_is_refused_with_the_estimate(monkeypatch):
    config = TrainConfig(env=KDTEnvConfig(size=64))
    preflight.check_machine(config)  # fits this machine
    monkeypatch.setattr(preflight, "available_memory", lambda: 100 * 2**20)
    with pytest.raises(ValueError, match=r"env.size=64 .* needs about 0\.\d GiB .* 0\.1 GiB"):
        preflight.check_machine(config)


def test_a_capacity_below_the_regions_is_refused():
    with pytest.raises(ValueError, match="manager.capacity must be >= 8"):
        preflight.check_machine(TrainConfig(manager=ManagerConfig(capacity=7)))
