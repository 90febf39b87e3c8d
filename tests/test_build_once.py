"""The config travels one way (issue 24, item 4): each part is built once before the first step.

Counted by wrapping the constructors of every compression (``StateCompression.__init__``) and of
every bare env (``EnvBase.__init__`` of anything but a ``TransformedEnv``) while
``HRLTrainer.from_config`` builds a run. Before the families were types (at 7086868) a one-hot
8x8 run built 2 compressions and 1 env there (plus 1 compression in each of the recipe's two
preflights), a fitted (graph) run 3 compressions and 2 envs, an ``mlp``-encoder run 3
compressions and 2 envs, a flat baseline 2 envs.
"""

from __future__ import annotations

import collections
from dataclasses import replace
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from tiny_runs import TINY, tiny_config
from torchrl.envs import EnvBase, TransformedEnv

from torchrl_hrl.compression.base import StateCompression
from torchrl_hrl.experiment import FlatPPOConfig, HRLTrainer, ReplayConfig
from torchrl_hrl.experiment.cli import command_line
from torchrl_hrl.experiment.cli.command_line import check_command_line, check_machine_once


@pytest.fixture
def built(monkeypatch) -> collections.Counter:
    """Counts of the compressions and bare envs constructed while the fixture lives."""
    counts: collections.Counter = collections.Counter()
    compression_init, env_init = StateCompression.__init__, EnvBase.__init__

    def counted_compression(self, *args, **kwargs):
        counts["compressions"] += 1
        compression_init(self, *args, **kwargs)

    def counted_env(self, *args, **kwargs):
        if not isinstance(self, TransformedEnv):
            counts["envs"] += 1
        env_init(self, *args, **kwargs)

    monkeypatch.setattr(StateCompression, "__init__", counted_compression)
    monkeypatch.setattr(EnvBase, "__init__", counted_env)
    return counts


@pytest.mark.parametrize(
    ("name", "change", "expected"),
    [
        # the learner's tables and the collector's env stack share one compression
        ("one-hot", lambda c: c, {"compressions": 1, "envs": 1}),
        # the warm-up's fitted compression is the run's: the warm-up walks one env, the
        # collector steps another
        (
            "graph",
            lambda c: replace(c, env=replace(c.env, compression="graph")),
            {"compressions": 1, "envs": 2},
        ),
        # the env stack's spec sizes the mlp workers and the flat agent's networks
        (
            "mlp",
            lambda c: replace(c, worker=replace(c.worker, encoder="mlp", input_keys=["position"])),
            {"compressions": 1, "envs": 1},
        ),
        (
            "flat_ppo",
            lambda c: replace(c, agent=FlatPPOConfig(), replay=ReplayConfig()),
            {"envs": 1},
        ),
    ],
)
def test_a_run_builds_each_part_once(tmp_path: Path, built, name, change, expected):
    trainer = HRLTrainer.from_config(change(tiny_config()), tmp_path)
    try:
        assert dict(built) == expected, name
    finally:
        trainer.collector.shutdown()


def test_the_recipe_checks_the_machine_once(monkeypatch):
    calls = []
    monkeypatch.setattr(command_line, "check_machine", calls.append)
    monkeypatch.setattr(command_line, "_MACHINE_CHECKED", set())
    assert check_command_line(TINY) is None  # the command line's check, before Hydra starts
    with initialize_config_dir(config_dir=str(command_line.CONFIG_DIR), version_base="1.3"):
        config = command_line.validated_config(compose(config_name="train", overrides=TINY))
    check_machine_once(config)  # the recipe's, in the job
    assert len(calls) == 1 and calls[0] == config
