"""The machine checks before a run: memory estimate and its refusal, the option capacity, the
time until the first episode and its refusal."""

from __future__ import annotations

import pytest

from torchrl_hrl.experiment import (
    CollectorConfig,
    KDTEnvConfig,
    ManagerConfig,
    TrainConfig,
    preflight,
)
from torchrl_hrl.experiment.build import make_compression
from torchrl_hrl.experiment.config import PreflightConfig
from torchrl_hrl.options import WorkerConfig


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


@pytest.fixture
def two_cores_ample_memory(monkeypatch):
    """The development machine's 2 cores, and memory enough for any of these runs."""
    monkeypatch.setattr(preflight.os, "cpu_count", lambda: 2)
    monkeypatch.setattr(preflight, "available_memory", lambda: 2**50)


@pytest.mark.parametrize(
    ("config", "part"),
    [
        (TrainConfig(worker=WorkerConfig(hidden=100000)), "batches of 3.4"),
        (TrainConfig(env=KDTEnvConfig(size=200)), "start 13 s, then up to 75 batches of 7."),
        (
            TrainConfig(
                env=KDTEnvConfig(num_envs=64),
                collector=CollectorConfig(kind="multisync", workers=64),
            ),
            "start 128 s",
        ),
    ],
    ids=["worker.hidden=100000", "env.size=200", "collector.workers=64"],
)
def test_a_run_that_would_not_reach_its_first_episode_in_minutes_is_refused(
    two_cores_ample_memory, config: TrainConfig, part: str
):
    """The cases issue 28 found accepted, then making no progress for minutes; raising or
    switching off preflight.first_episode_s lets them through."""
    with pytest.raises(ValueError, match=r"the first episode would end about \d+ s after") as error:
        preflight.check_machine(config)
    assert part in str(error.value) and "past preflight.first_episode_s=120" in str(error.value)
    config.preflight = PreflightConfig(first_episode_s=None)
    preflight.check_machine(config)
    config.preflight = PreflightConfig(first_episode_s=3600)
    preflight.check_machine(config)


def test_the_time_estimate_follows_the_workers_cores_networks_and_tables(two_cores_ample_memory):
    def first_episode_s(**fields) -> float:
        return preflight.estimate_time(TrainConfig(**fields)).first_episode_s

    default = first_episode_s()
    assert default < 10  # the default 8x8 run: its first episode within seconds
    workers = [
        first_episode_s(
            env=KDTEnvConfig(num_envs=16), collector=CollectorConfig(kind="multisync", workers=w)
        )
        for w in (2, 4, 8)
    ]
    assert workers[0] < workers[1] < workers[2]  # 1, 2 and 4 rounds of starts on 2 cores
    assert workers[2] - workers[1] > 2 * preflight.WORKER_START_CPU_S - 1
    wider = [first_episode_s(worker=WorkerConfig(hidden=h)) for h in (64, 4096, 16384)]
    assert wider[0] < wider[1] < wider[2]
    larger = [first_episode_s(env=KDTEnvConfig(size=s)) for s in (8, 64, 128)]
    assert larger[0] < larger[1] < larger[2] < 2 * 120  # 128: measured 85 s to its 75th batch


def test_a_multi_process_runs_memory_counts_its_workers(monkeypatch):
    config = TrainConfig(
        env=KDTEnvConfig(num_envs=64), collector=CollectorConfig(kind="multisync", workers=64)
    )
    estimate = preflight.estimate_memory(config, make_compression(config))
    assert estimate.peak > 64 * preflight.BASE_BYTES  # each worker is a process of its own
    monkeypatch.setattr(preflight, "available_memory", lambda: 16 * 2**30)
    with pytest.raises(ValueError, match="64 collector.workers.* or fewer workers"):
        preflight.check_machine(config)
