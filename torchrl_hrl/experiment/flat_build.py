"""The actor and critic of a flat baseline from a :class:`TrainConfig` (the kinds of
:mod:`torchrl_hrl.experiment.agents.flat`, whose configs build their losses and updaters). Its
env and collector come from :func:`~torchrl_hrl.experiment.make_env` and
:func:`~torchrl_hrl.experiment.make_collector`, which leave the option machinery out for it."""

from __future__ import annotations

from torchrl.data import Composite

from torchrl_hrl.baselines.flat_agent import FlatActorCritic, discrete_input
from torchrl_hrl.baselines.flat_learners import FlatSILUpdater, PPOUpdater
from torchrl_hrl.experiment.build import observation_spec, task_shape
from torchrl_hrl.experiment.config import TrainConfig


def flat_input_keys(config: TrainConfig) -> list[str]:
    """``agent.input_keys``, or the env family's default ones (``flat_input_keys``: the cell and
    the stage, and on MiniGrid the facing, the information the hierarchy's manager and workers
    have between them; a gymnasium env has none: name them)."""
    if config.agent.input_keys:
        return list(config.agent.input_keys)
    if not config.env.flat_input_keys:
        raise ValueError(
            f"agent.input_keys: env.name={config.env.name} has no default flat observation; "
            "name its discrete observation keys (e.g. agent.input_keys=[position,stage])"
        )
    return list(config.env.flat_input_keys)


def make_flat_agent(config: TrainConfig, spec: Composite | None = None) -> FlatActorCritic:
    """The actor and critic over ``flat_input_keys``, sized by the env stack's observation
    ``spec`` (read off a one-grid stack of its own when ``None``)."""
    spec = observation_spec(config) if spec is None else spec
    input_keys = flat_input_keys(config)
    agent = FlatActorCritic(
        input_keys,
        [discrete_input(spec, key) for key in input_keys],
        task_shape(config).num_actions,
        hidden_size=config.agent.hidden_size,
        num_layers=config.agent.num_layers,
    )
    return agent.to(config.device)


def make_flat_updater(config: TrainConfig, agent: FlatActorCritic) -> PPOUpdater | FlatSILUpdater:
    """``agent``'s updater as ``config.agent``'s kind builds it (its losses with GAE, Adam, and
    for "flat_sil" its buffer of episodes)."""
    return config.agent.build_updater(config, agent)
