"""One source of defaults: every constructor's default is the recipe's value.

Each keyword argument of the parts a user composes by hand (``examples/compose_by_hand.py``)
that the recipe sets from its config must default to that config field's default, so that a
loop built from the constructors' defaults is the recipe's agent (the example, left at the
defaults, gives the recipe's golden episodes: tests/test_compose_by_hand.py). Every other
keyword argument with a default is listed in ``NOT_RECIPE_SETTINGS`` with why, and every field of
the hierarchy's config groups is named here, so neither side can gain a setting the other lacks.
"""

from __future__ import annotations

import inspect
from dataclasses import fields

import pytest

from torchrl_hrl import (
    OptionRegistry,
    OptionSegmentRelabeler,
    OptionTermination,
    OptionWorkers,
    RelabeledValueLoss,
    SILLoss,
    TabularManager,
    WorkerReward,
    make_sil_buffer,
    make_worker_a2c_loss,
)
from torchrl_hrl.experiment.config import LossConfig, ManagerConfig, ReplayConfig
from torchrl_hrl.learner import HRLUpdater
from torchrl_hrl.options import OptionRewards

GROUPS = {"manager": ManagerConfig(), "loss": LossConfig(), "replay": ReplayConfig()}

# (constructor, argument) -> the config field whose value the recipe passes for it
RECIPE_SETTINGS = {
    (OptionRegistry, "capacity"): "manager.capacity",
    (TabularManager, "alpha"): "manager.alpha",
    (TabularManager, "gamma"): "manager.gamma",
    (TabularManager, "epsilon_init"): "manager.epsilon_init",
    (TabularManager, "epsilon_decay"): "manager.epsilon_decay",
    (TabularManager, "epsilon_min"): "manager.epsilon_min",
    (TabularManager, "reference_update"): "manager.reference_update",
    (TabularManager, "credit_exploration"): "manager.credit_exploration",
    (TabularManager, "exploration"): "manager.exploration",
    (TabularManager, "epsilon_schedule"): "manager.epsilon_schedule",
    (TabularManager, "count_lambda"): "manager.count_lambda",
    (OptionTermination, "option_max_steps"): "manager.option_max_steps",
    (OptionTermination, "gamma"): "manager.gamma",
    (OptionRewards, "success"): "manager.success_reward",
    (OptionRewards, "wrong_region"): "manager.wrong_region_reward",
    (OptionRewards, "task_success"): "manager.task_success_reward",
    (OptionSegmentRelabeler, "option_max_steps"): "manager.option_max_steps",
    (OptionSegmentRelabeler, "gamma"): "loss.gamma",
    (make_worker_a2c_loss, "gamma"): "loss.gamma",
    (make_worker_a2c_loss, "gae_lambda"): "loss.gae_lambda",
    (make_worker_a2c_loss, "entropy_coeff"): "loss.entropy_coeff",
    (make_worker_a2c_loss, "critic_coeff"): "loss.critic_coeff",
    (SILLoss, "policy_coeff"): "loss.sil_policy_coeff",
    (SILLoss, "value_coeff"): "loss.sil_value_coeff",
    (RelabeledValueLoss, "gamma"): "loss.gamma",
    (RelabeledValueLoss, "critic_lambda"): "loss.critic_lambda",
    (OptionWorkers.make_optimizer, "lr"): "loss.lr",
    (OptionWorkers.make_optimizer, "eps"): "loss.adam_eps",
    (HRLUpdater, "sil_updates"): "loss.sil_updates",
    (HRLUpdater, "critic_updates"): "loss.critic_updates",
    (HRLUpdater, "max_grad_norm"): "loss.max_grad_norm",
    (make_sil_buffer, "capacity"): "replay.capacity",
    (make_sil_buffer, "batch_size"): "replay.batch_size",
    (make_sil_buffer, "alpha"): "replay.alpha",
    (make_sil_buffer, "beta"): "replay.beta",
}

# keyword arguments with a default that no config field sets, and why
NOT_RECIPE_SETTINGS = {
    (OptionRegistry, "num_stages"): "the env's task (task_shape), not a setting",
    (TabularManager, "runs"): "a batched seed group's seed count (seeds=), not a setting",
    (OptionRegistry, "num_events"): "the env's task (task_shape), not a setting",
    (OptionSegmentRelabeler, "rewards"): "OptionRewards, checked field by field above",
    (OptionSegmentRelabeler, "worker_keys"): "the workers' in_keys, not a setting",
    (WorkerReward, "rewards"): "OptionRewards, checked field by field above",
    (make_worker_a2c_loss, "loss_critic_type"): "TorchRL's l2, which the recipe keeps",
    (SILLoss, "entropy_coeff"): "the recipe has no SIL entropy term (0 drops it)",
    (SILLoss, "reduction"): "the mean, which the recipe keeps",
    (SILLoss, "use_prioritized_weights"): "read from the sample, which the recipe keeps",
    (SILLoss, "functional"): "speed only: the recipe's False gives the same numbers",
    (RelabeledValueLoss, "delay_value"): "no target critic, which the recipe keeps",
    (RelabeledValueLoss, "loss_function"): "l2, which the recipe keeps",
    (RelabeledValueLoss, "reduction"): "the mean, which the recipe keeps",
    (RelabeledValueLoss, "use_prioritized_weights"): "read from the sample, as the recipe",
    (make_sil_buffer, "backend"): "the sampler's implementation, same numbers",
    (make_sil_buffer, "device"): "the run's device (TrainConfig.device)",
}


def _defaults(constructor) -> dict:
    target = constructor.__init__ if inspect.isclass(constructor) else constructor
    return {
        name: parameter.default
        for name, parameter in inspect.signature(target).parameters.items()
        if parameter.default is not inspect.Parameter.empty
    }


def _config_value(path: str):
    group, name = path.split(".")
    return getattr(GROUPS[group], name)


@pytest.mark.parametrize(
    ("constructor", "argument"),
    list(RECIPE_SETTINGS),
    ids=lambda item: getattr(item, "__qualname__", item),
)
def test_the_constructors_default_is_the_recipes_value(constructor, argument):
    assert _defaults(constructor)[argument] == _config_value(RECIPE_SETTINGS[constructor, argument])


def test_every_default_is_a_recipe_setting_or_says_why_not():
    constructors = {constructor for constructor, _ in (*RECIPE_SETTINGS, *NOT_RECIPE_SETTINGS)}
    for constructor in constructors:
        for argument in _defaults(constructor):
            assert (constructor, argument) in RECIPE_SETTINGS | NOT_RECIPE_SETTINGS, (
                f"{constructor.__qualname__}({argument}=...) is neither a recipe setting nor "
                "listed with why not"
            )


def test_every_field_of_the_hierarchys_groups_has_its_constructor():
    named = set(RECIPE_SETTINGS.values())
    for group, config in GROUPS.items():
        for item in fields(config):
            assert f"{group}.{item.name}" in named, f"{group}.{item.name} feeds no constructor"


def test_the_bonuses_of_the_labellers_are_the_recipes():
    manager = ManagerConfig()
    recipe = OptionRewards(
        success=manager.success_reward,
        wrong_region=manager.wrong_region_reward,
        task_success=manager.task_success_reward,
    )
    assert _defaults(OptionSegmentRelabeler)["rewards"] == recipe
    assert _defaults(WorkerReward)["rewards"] == recipe


@pytest.mark.parametrize(("regions", "events"), [(8, 3), (61, 3), (4, 1)])
def test_the_registrys_default_capacity_is_the_recipes(regions, events):
    registry = OptionRegistry(num_regions=regions, num_stages=events, num_events=events)
    assert registry.capacity == ManagerConfig().option_capacity(regions, events)
