"""Env families and agent kinds as config classes: the command lines compose to the right class,
a saved config rebuilds it (one saved before the split too), and each class holds its own fields
only."""

from __future__ import annotations

from dataclasses import asdict, replace

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from torchrl_hrl.envs.family import EnvConfig, env_families, env_options
from torchrl_hrl.experiment import (
    FlatPPOConfig,
    FlatSILConfig,
    GymEnvConfig,
    HRLAgentConfig,
    KDTEnvConfig,
    MiniGridEnvConfig,
    TrainConfig,
)
from torchrl_hrl.experiment.agents import agent_kinds, agent_options
from torchrl_hrl.experiment.cli.command_line import CONFIG_DIR, check_command_line
from torchrl_hrl.experiment.cli.config_store import register_configs
from torchrl_hrl.experiment.config import TransferRunConfig

#: A config as ``asdict`` saved it before the families were split (checkpoints, summary.json):
#: one env dict with every family's fields, one agent dict with every kind's.
OLD_ENV = {
    "name": "kdt",
    "id": "MiniGrid-DoorKey-8x8-v0",
    "size": 16,
    "region_size": 4,
    "compression": "connected",
    "kmeans_k": None,
    "region_cells": 16,
    "warmup_steps": 200,
    "regions": [],
    "num_envs": 32,
    "slip": 0.1,
    "max_steps": 300,
    "interaction": "contact",
    "layout": "per_run",
    "fixed_start": False,
    "bump_penalty": 0.0,
    "reward": "progress",
    "task": 2,
    "keep_door": False,
    "actions": [],
}
OLD_AGENT = {
    "kind": "hrl",
    "input_keys": [],
    "hidden_size": 64,
    "num_layers": 2,
    "lr": 3e-4,
    "gamma": 0.99,
    "gae_lambda": 0.95,
    "entropy_coeff": 0.01,
    "critic_coeff": 0.5,
    "max_grad_norm": 0.5,
    "steps_per_batch": 128,
    "epochs": 4,
    "minibatches": 4,
    "clip_epsilon": 0.2,
    "sil_updates": 4,
    "sil_value_coeff": 0.01,
}


def old_config(env: dict | None = None, agent: dict | None = None) -> dict:
    config = asdict(TrainConfig())
    config["env"] = OLD_ENV | (env or {})
    config["agent"] = OLD_AGENT | (agent or {})
    return config


def test_a_config_saved_before_the_split_loads_as_its_family_and_kind():
    config = TrainConfig.from_dict(old_config())
    assert config.env == KDTEnvConfig(size=16, num_envs=32, slip=0.1, task=2)
    assert config.agent == HRLAgentConfig()
    minigrid = TrainConfig.from_dict(
        old_config({"name": "minigrid", "id": "MiniGrid-FourRooms-v0", "size": 8, "slip": 0.2})
    )
    assert minigrid.env == MiniGridEnvConfig(id="MiniGrid-FourRooms-v0", num_envs=32, task=2)
    flat = TrainConfig.from_dict(old_config(agent={"kind": "flat_sil", "lr": 7e-4}))
    assert flat.agent == FlatSILConfig(lr=7e-4, steps_per_batch=128)
    # this version's dicts round-trip
    for saved in (config, minigrid, flat):
        assert TrainConfig.from_dict(asdict(saved)) == saved


def test_a_renamed_key_of_a_saved_config_loads_under_its_new_name():
    saved = asdict(TrainConfig())
    del saved["manager"]["task_success_reward"]
    saved["manager"]["task_reward"] = 0.7  # the old name, as a checkpoint before it holds it
    assert TrainConfig.from_dict(saved).manager.task_success_reward == 0.7


def test_a_saved_config_with_a_key_no_version_had_is_refused():
    with pytest.raises(ValueError, match=r"env: unknown config keys \['colour'\]"):
        TrainConfig.from_dict(old_config({"colour": "red"}))
    with pytest.raises(ValueError, match="env.name='atari' is not a registered env family"):
        TrainConfig.from_dict(old_config({"name": "atari"}))
    with pytest.raises(ValueError, match="agent.kind must be one of"):
        TrainConfig.from_dict(old_config(agent={"kind": "dqn"}))


def test_every_family_and_kind_is_registered_with_its_options():
    assert {"kdt", "minigrid", "gym"} <= set(env_families())
    options = env_options()
    assert {(name, type(config)) for name, config in options.items()} >= {
        ("kdt8", KDTEnvConfig),
        ("kdt16", KDTEnvConfig),
        ("kdt24", KDTEnvConfig),
        ("kdt32", KDTEnvConfig),
        ("minigrid", MiniGridEnvConfig),
        ("gym", GymEnvConfig),
    }
    assert [options[f"kdt{size}"].size for size in (8, 16, 24, 32)] == [8, 16, 24, 32]
    assert {(name, type(config)) for name, config in agent_options().items()} >= {
        ("hrl", HRLAgentConfig),
        ("flat_ppo", FlatPPOConfig),
        ("flat_sil", FlatSILConfig),
    }
    assert set(agent_kinds()) >= {"hrl", "flat_ppo", "flat_sil"}


def test_a_family_instance_is_stored_in_the_base_typed_field():
    # the measured OmegaConf behaviour the schema relies on: a node typed by the base class
    # takes a subclass's node on merge, and to_object gives the subclass
    schema = OmegaConf.structured(TrainConfig)
    schema.env = OmegaConf.structured(EnvConfig)
    merged = OmegaConf.merge(schema, {"env": OmegaConf.structured(MiniGridEnvConfig())})
    assert OmegaConf.get_type(merged.env) is MiniGridEnvConfig
    assert isinstance(OmegaConf.to_object(merged).env, MiniGridEnvConfig)


@pytest.mark.parametrize(
    ("overrides", "env_class", "agent_class", "checks"),
    [
        ([], KDTEnvConfig, HRLAgentConfig, {"env.size": 8, "env.num_envs": 16}),
        (["env=kdt16", "worker=multihead"], KDTEnvConfig, HRLAgentConfig, {"env.size": 16}),
        (["env=kdt32"], KDTEnvConfig, HRLAgentConfig, {"env.size": 32, "env.num_envs": 32}),
        (
            ["env=minigrid", "env.id=MiniGrid-DoorKey-16x16-v0"],
            MiniGridEnvConfig,
            HRLAgentConfig,
            {"env.id": "MiniGrid-DoorKey-16x16-v0"},
        ),
        (["env=gym"], GymEnvConfig, HRLAgentConfig, {"env.reward": "native"}),
        (["agent=flat_ppo"], KDTEnvConfig, FlatPPOConfig, {"agent.lr": 3e-4}),
        (["agent=flat_sil"], KDTEnvConfig, FlatSILConfig, {"agent.steps_per_batch": 5}),
        (["env.slip=0.1", "env.compression=graph"], KDTEnvConfig, HRLAgentConfig, {}),
    ],
)
def test_the_command_lines_compose_to_their_family_and_kind(
    overrides, env_class, agent_class, checks
):
    register_configs()
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        config = OmegaConf.to_object(compose(config_name="train", overrides=overrides))
    assert type(config.env) is env_class and type(config.agent) is agent_class
    for dotted, value in checks.items():
        group, key = dotted.split(".")
        assert getattr(getattr(config, group), key) == value


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["env=minigrid", "env.slip=0.3"], "slip"),  # a Key-Door-Treasure field
        (["env.id=MiniGrid-FourRooms-v0"], "id"),  # a MiniGrid field, on kdt8
        (["agent=flat_ppo", "agent.sil_updates=2"], "sil_updates"),
        (["env.foo=1"], "env.foo is not a config key"),
    ],
)
def test_another_familys_field_is_refused_on_the_command_line(overrides, message):
    line = check_command_line(["logger.progress=false", *overrides])
    assert line is not None and line.startswith("config error: ") and message in line


def test_the_transfer_recipe_composes_a_gymnasium_task_sequence():
    register_configs()
    ids = ["torchrl_hrl/KeyDoorTreasure-8x8-v0", "torchrl_hrl/KeyDoorTreasure-8x8-v0"]
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        composed = compose(
            config_name="transfer",
            overrides=["env=gym", "tasks=2", f"transfer.env_ids=[{','.join(ids)}]"],
        )
    config = OmegaConf.to_object(composed)
    assert isinstance(config, TransferRunConfig) and config.transfer.env_ids == ids


def test_a_checkpoint_saved_before_the_split_resumes_and_evaluates(tmp_path):
    """A run's checkpoint whose config is in the one-class form of before the split: the resume
    compares it as this version's classes hold it (no change), and evaluation rebuilds it."""
    from tiny_runs import tiny_config

    from torchrl_hrl.experiment import HRLTrainer, evaluate, load_checkpoint, save_checkpoint
    from torchrl_hrl.experiment.checkpoint import CHECKPOINT_NAME

    config = tiny_config(episodes=6)
    HRLTrainer.from_config(config, tmp_path).train()
    path = tmp_path / CHECKPOINT_NAME
    state = load_checkpoint(path)
    saved = state["config"]
    new_env = saved["env"]
    state["config"] = saved | {
        "env": OLD_ENV | new_env | {"id": "MiniGrid-DoorKey-8x8-v0", "reward": "progress"},
        "agent": OLD_AGENT,
    }
    assert set(state["config"]["env"]) > set(new_env)  # the old form: every family's fields
    save_checkpoint(state, path)
    resumed = replace(config, resume=str(tmp_path), episodes=8)
    summary = HRLTrainer.from_config(resumed, tmp_path).train()
    assert summary["episodes"] == 8 and summary["changes"] == [
        {"episode": 6, "key": "episodes", "old": 6, "new": 8}
    ]
    assert len(evaluate(tmp_path, episodes=2)) == 2
