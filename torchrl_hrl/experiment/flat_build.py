"""Factories of a flat baseline's learner from a :class:`TrainConfig` (``agent.kind`` "flat_ppo"
or "flat_sil"): its actor and critic, its losses and its updater. Its env and collector come
from :func:`~torchrl_hrl.experiment.make_env` and :func:`~torchrl_hrl.experiment.make_collector`,
which leave the option machinery out for it."""

from __future__ import annotations

import torch
from torchrl.objectives import A2CLoss, ClipPPOLoss
from torchrl.objectives.utils import ValueEstimators

from torchrl_hrl import keys
from torchrl_hrl.baselines import EpisodeReturns
from torchrl_hrl.baselines.flat_agent import FlatActorCritic, discrete_input
from torchrl_hrl.baselines.flat_learners import FlatSILUpdater, PPOUpdater
from torchrl_hrl.data import make_sil_buffer
from torchrl_hrl.experiment.build import make_env, task_shape
from torchrl_hrl.experiment.config import TrainConfig
from torchrl_hrl.objectives import SILLoss

#: What a flat agent sees by default: the cell and the stage (and on MiniGrid the facing), the
#: information the hierarchy's manager and workers have between them.
DEFAULT_INPUT_KEYS = {
    "kdt": (keys.POSITION, keys.STAGE),
    "minigrid": (keys.POSITION, "direction", keys.STAGE),
}


def flat_input_keys(config: TrainConfig) -> list[str]:
    """``agent.input_keys``, or the env's default ones (a gymnasium env has none: name them)."""
    if config.agent.input_keys:
        return list(config.agent.input_keys)
    if config.env.name not in DEFAULT_INPUT_KEYS:
        raise ValueError(
            f"agent.input_keys: env.name={config.env.name} has no default flat observation; "
            "name its discrete observation keys (e.g. agent.input_keys=[position,stage])"
        )
    return list(DEFAULT_INPUT_KEYS[config.env.name])


def make_flat_agent(config: TrainConfig) -> FlatActorCritic:
    """The actor and critic over ``flat_input_keys``, sized by one env's specs."""
    env = make_env(config, num_envs=1)
    spec = env.observation_spec
    env.close()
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
    """``agent.kind``'s losses (with GAE), Adam, and for "flat_sil" its buffer of episodes."""
    agent_cfg = config.agent
    # fused: one kernel for all parameter tensors, as the hierarchy's optimiser
    optimizer = torch.optim.Adam(agent.parameters(), lr=agent_cfg.lr, fused=True)
    common = {
        "entropy_coeff": agent_cfg.entropy_coeff,
        "critic_coeff": agent_cfg.critic_coeff,
        "loss_critic_type": "l2",
    }
    if agent_cfg.kind == "flat_ppo":
        loss = ClipPPOLoss(
            agent.actor,
            agent.value,
            clip_epsilon=agent_cfg.clip_epsilon,
            normalize_advantage=True,
            **common,
        )
        loss.make_value_estimator(
            ValueEstimators.GAE, gamma=agent_cfg.gamma, lmbda=agent_cfg.gae_lambda
        )
        return PPOUpdater(
            agent,
            loss,
            optimizer,
            epochs=agent_cfg.epochs,
            minibatches=agent_cfg.minibatches,
            max_grad_norm=agent_cfg.max_grad_norm,
        )
    a2c = A2CLoss(agent.actor, agent.value, **common)
    a2c.make_value_estimator(ValueEstimators.GAE, gamma=agent_cfg.gamma, lmbda=agent_cfg.gae_lambda)
    return FlatSILUpdater(
        agent,
        a2c,
        SILLoss(agent.actor, agent.value, value_coeff=agent_cfg.sil_value_coeff, functional=False),
        optimizer,
        make_sil_buffer(
            capacity=config.replay.capacity,
            batch_size=config.replay.batch_size,
            alpha=config.replay.alpha,
            beta=config.replay.beta,
            device=config.device,
        ),
        EpisodeReturns(
            [*agent.input_keys, keys.ACTION], gamma=agent_cfg.gamma, max_steps=config.env.max_steps
        ),
        sil_updates=agent_cfg.sil_updates,
        max_grad_norm=agent_cfg.max_grad_norm,
    )
