"""Factories of a run's parts from a :class:`TrainConfig`: env, agent, losses, replay, collector.

The env side (:func:`make_env`) holds no learner state: the base env, the compression, torchrl's
``InitTracker``, the option-state primer and the stateless ``OptionTermination``. Everything
that learns or discovers (:func:`make_agent`) lives in the learner process; a multi-process
collector (:func:`make_collector`) builds one env per worker from :func:`make_env` and receives
the registry, the Q-table and the worker networks as policy weights.
"""

from __future__ import annotations

import importlib
import math
from dataclasses import dataclass, replace
from functools import partial
from typing import Any

import gymnasium as gym
import torch
from tensordict.nn import TensorDictModuleBase
from torchrl.collectors import Collector, MultiAsyncCollector, MultiSyncCollector
from torchrl.data import TensorDictReplayBuffer
from torchrl.envs import Compose, EnvBase, InitTracker, StepCounter, TransformedEnv
from torchrl.envs.utils import ExplorationType
from torchrl.weight_update import SharedMemWeightSyncScheme

from torchrl_hrl import keys
from torchrl_hrl.compression import ConnectedRegionCompression, RegionCompression
from torchrl_hrl.compression.base import StateCompression
from torchrl_hrl.data import OptionSegmentRelabeler, make_sil_buffer
from torchrl_hrl.envs import EnvRowIndex
from torchrl_hrl.envs.gym import ProgressReward, StageEvents
from torchrl_hrl.envs.gym.batch import batched_gym_env
from torchrl_hrl.envs.kdt import KeyDoorTreasureConfig, KeyDoorTreasureEnv, Stage
from torchrl_hrl.experiment.config import FITTED_COMPRESSIONS, TrainConfig
from torchrl_hrl.learner import Agent, Losses
from torchrl_hrl.objectives import RelabeledValueLoss, SILLoss, make_worker_a2c_loss
from torchrl_hrl.options import (
    HierarchicalPolicy,
    OptionDiscovery,
    OptionRegistry,
    OptionRewards,
    OptionTermination,
    OptionWorkers,
    TabularManager,
    WorkerReward,
    option_state_primer,
)

# Seeds of the env streams of collector workers 1, 2, ... (worker 0 uses the run's seed as is,
# so a single-process run is unchanged); the layout is always drawn from the run's seed.
_STREAM_SEED_STRIDE = 1_000_003


# ------------------------------------------------------------------------------------ env side
@dataclass(frozen=True)
class TaskShape:
    """What the learner's tables are sized by: the env's task stages and its action count."""

    num_stages: int  # stages; the task events are 1 .. num_stages (the last: the goal)
    num_actions: int


def task_shape(config: TrainConfig) -> TaskShape:
    """The stages and actions of ``config.env``'s task. (The MiniGrid modules are imported
    here and below only when used: ``minigrid`` adds a quarter second to every import.)"""
    if config.env.name == "gym":
        return _gym_task_shape(_make_gym_base(config, num_envs=1), config.env.id)
    if config.env.name == "minigrid":
        from torchrl_hrl.envs.minigrid.env import DEFAULT_MAX_DOORS, MINIGRID_ACTIONS

        # the stage counts doors opened, their keys and a useful key in hand: at most
        # 2 * max_doors
        return TaskShape(
            num_stages=2 * DEFAULT_MAX_DOORS + 1,
            num_actions=len(config.env.actions) or MINIGRID_ACTIONS,
        )
    rules = KeyDoorTreasureConfig(size=config.env.size, interaction=config.env.interaction)
    return TaskShape(num_stages=len(Stage), num_actions=rules.num_actions)


def most_task_reward(config: TrainConfig) -> int:
    """The most task reward of an episode of ``config.env``'s task, as the episode log counts
    it (the final stage plus the goal): its number of task events. On Key-Door-Treasure and
    gymnasium envs :func:`task_shape`'s ``num_stages`` (the highest stage, plus the goal: 3 on
    Key-Door-Treasure); on MiniGrid, where ``task_shape`` bounds every layout, the layout's
    (:func:`~torchrl_hrl.envs.minigrid.env.most_task_reward`: 1 on FourRooms)."""
    if config.env.name == "minigrid":
        from torchrl_hrl.envs.minigrid.env import most_task_reward as layout_most_task_reward

        return layout_most_task_reward(
            config.env.id, seed=config.seed, env_kwargs=_minigrid_kwargs(config)
        )
    return task_shape(config).num_stages


def _gym_task_shape(base: EnvBase, env_id: str) -> TaskShape:
    """Stages and actions of a gymnasium env, read off its specs: ``stage`` and the action
    must be discrete."""
    specs = {"stage": base.observation_spec.get("stage", None), "action": base.action_spec}
    counts = {}
    for name, spec in specs.items():
        if spec is None:
            raise ValueError(
                f"env.id={env_id}: its observation has no 'stage' key (it has "
                f"{sorted(base.observation_spec.keys())}); observe the task stage as an integer "
                "(0 when the task has no sub-goals)"
            )
        counts[name] = getattr(getattr(spec, "space", None), "n", None)
        if not isinstance(counts[name], int):
            raise ValueError(f"env.id={env_id}: its {name} space must be Discrete, got {spec}")
    return TaskShape(num_stages=counts["stage"], num_actions=counts["action"])


def _gym_compression(config: TrainConfig) -> StateCompression:
    """``env.compression`` "module:function" of a gym run, called."""
    module_name, _, function_name = config.env.compression.partition(":")
    try:
        function = getattr(importlib.import_module(module_name), function_name)
    except (ImportError, AttributeError) as error:
        raise ValueError(
            f"env.compression={config.env.compression}: cannot import it ({error})"
        ) from None
    compression = function()
    if not isinstance(compression, StateCompression):
        raise ValueError(
            f"env.compression={config.env.compression} returned {type(compression).__name__}, "
            "not a torchrl_hrl.compression.StateCompression"
        )
    return compression


def _make_gym_base(config: TrainConfig, num_envs: int) -> EnvBase:
    """``num_envs`` of the gymnasium env ``config.env.id``, seeded from the run's seed."""
    module_name, _, env_name = config.env.id.rpartition(":")
    try:  # what gym.make("module:Id") does, with one-line errors
        if module_name:
            importlib.import_module(module_name)
        gym.spec(env_name)
    except (ImportError, gym.error.Error) as error:
        raise ValueError(f"env.id={config.env.id}: {error}") from None
    base = batched_gym_env([partial(gym.make, config.env.id)] * num_envs, device=config.device)
    base.set_seed(config.seed)
    return base


def grid_size(config: TrainConfig) -> tuple[int, int]:
    """``(width, height)`` of ``config.env``'s grid (Key-Door-Treasure or MiniGrid)."""
    if config.env.name == "minigrid":
        from torchrl_hrl.envs.minigrid.env import grid_shape

        return grid_shape(config.env.id)
    return config.env.size, config.env.size


def _fitted_compression(config: TrainConfig) -> StateCompression:
    """The saved partition ``env.regions`` of a kmeans / graph run, as its compression (the
    modules are imported here: scikit-learn and networkx cost a second to import)."""
    from torchrl_hrl.compression.graph import TransitionGraphCompression
    from torchrl_hrl.compression.kmeans import KMeansCompression

    env_cfg = config.env
    if not env_cfg.regions:
        raise ValueError(
            f"env.compression={env_cfg.compression} needs its fitted partition in env.regions: "
            "HRLTrainer.from_config fits one in a warm-up (torchrl_hrl.experiment.warmup)"
        )
    width, height = grid_size(config)
    if len(env_cfg.regions) != width * height:
        raise ValueError(
            f"env.regions must hold one region per cell of the {width} x {height} grid "
            f"({width * height} values), got {len(env_cfg.regions)}"
        )
    table = torch.tensor(env_cfg.regions, dtype=torch.long).view(height, width)
    compression_class = {"kmeans": KMeansCompression, "graph": TransitionGraphCompression}
    return compression_class[env_cfg.compression](table, with_direction=env_cfg.name == "minigrid")


def make_compression(config: TrainConfig) -> StateCompression:
    """The compression of ``config.env`` (stateless; the connected one reads the env's walls;
    MiniGrid's tiling also gives the worker the agent's facing; a gym run's is the user's;
    kmeans / graph read the partition their warm-up fitted, ``env.regions``)."""
    if config.env.name == "gym":
        return _gym_compression(config)
    if config.env.compression in FITTED_COMPRESSIONS:
        return _fitted_compression(config)
    if config.env.name == "minigrid":
        from torchrl_hrl.envs.minigrid import compression as minigrid_compression
        from torchrl_hrl.envs.minigrid import env as minigrid_env

        if config.env.compression == "connected":
            passable, doors = minigrid_env.layout_cells(
                config.env.id, seed=config.seed, env_kwargs=_minigrid_kwargs(config)
            )
            return minigrid_compression.connected_oriented_tiling(
                passable, config.env.region_size, doorways=doors
            )
        width, height = minigrid_env.grid_shape(config.env.id)
        return minigrid_compression.oriented_tiling(width, height, config.env.region_size)
    compression_class = {"tiles": RegionCompression, "connected": ConnectedRegionCompression}
    return compression_class[config.env.compression](
        size=config.env.size, region_size=config.env.region_size
    )


def _minigrid_kwargs(config: TrainConfig) -> dict[str, Any]:
    """Keyword arguments of ``gym.make`` for ``config.env``'s MiniGrid task."""
    return {"max_steps": config.env.max_steps}


def _make_minigrid_base(config: TrainConfig, num_envs: int):
    """The batched MiniGrid env of ``config.env`` (one layout per run, drawn from the seed; with
    ``env.task`` that task of the seed's world)."""
    from torchrl_hrl.envs.minigrid.env import make_minigrid_env

    return make_minigrid_env(
        config.env.id,
        num_envs=num_envs,
        seed=config.seed,
        layout=config.env.layout,
        device=config.device,
        actions=list(config.env.actions) or None,
        task=config.env.task,
        env_kwargs=_minigrid_kwargs(config),
    )


def _with_task_transforms(
    config: TrainConfig, base: EnvBase, num_stages: int, stream: int
) -> TransformedEnv:
    """A MiniGrid or gymnasium ``base`` under the method's transforms: compression, task events
    from the stage, the progress reward (``env.reward="progress"``), a step counter where the
    env has none (it also truncates at ``env.max_steps``), then the option machinery. A flat
    agent's env has the same events, reward and step counter, and neither the compression
    nor the option machinery."""
    env_cfg, manager_cfg = config.env, config.manager
    observed = set(base.observation_spec.keys())
    events = StageEvents(num_stages)
    options = config.agent.kind == "hrl"
    transforms = Compose(make_compression(config), events) if options else Compose(events)
    if env_cfg.reward == "progress":
        if keys.PROGRESS not in observed:
            raise ValueError(
                f"env.reward=progress: env.id={env_cfg.id} does not observe {keys.PROGRESS!r} "
                "(the highest stage of the episode); set env.reward=native"
            )
        transforms.append(ProgressReward(events.goal_event))
    if keys.ELAPSED_STEPS not in observed:
        transforms.append(
            StepCounter(max_steps=env_cfg.max_steps, step_count_key=keys.ELAPSED_STEPS)
        )
    if not options:
        return TransformedEnv(base, transforms)
    transforms.append(InitTracker())
    transforms.append(option_state_primer(batch_size=base.batch_size))
    transforms.append(
        OptionTermination(option_max_steps=manager_cfg.option_max_steps, gamma=manager_cfg.gamma)
    )
    if config.collector.kind == "multiasync":
        transforms.append(EnvRowIndex(first_row=stream * base.batch_size[0]))
    return TransformedEnv(base, transforms)


def make_base_env(config: TrainConfig, *, num_envs: int, stream: int = 0) -> EnvBase:
    """The bare env of ``config.env`` without any transform (Key-Door-Treasure or MiniGrid):
    ``num_envs`` grids of the layout drawn from ``config.seed``; on Key-Door-Treasure
    ``stream > 0`` gives them another random stream of slips and starts. The warm-up of a
    fitted compression walks it."""
    env_cfg = config.env
    if env_cfg.name == "minigrid":
        return _make_minigrid_base(config, num_envs)
    if env_cfg.name == "gym":
        return _make_gym_base(config, num_envs)
    base_env = KeyDoorTreasureEnv(
        size=env_cfg.size,
        batch_size=(num_envs,),
        slip=env_cfg.slip,
        max_steps=env_cfg.max_steps,
        interaction=env_cfg.interaction,
        layout=env_cfg.layout,
        share_layout=True,
        fixed_start=env_cfg.fixed_start,
        bump_penalty=env_cfg.bump_penalty,
        device=config.device,
        seed=config.seed,
        task=env_cfg.task,
        keep_door=env_cfg.keep_door,
    )
    if stream > 0:  # same layout, another stream of slips and starts
        base_env.dynamics.generator.manual_seed(config.seed + _STREAM_SEED_STRIDE * stream)
    return base_env


def make_env(
    config: TrainConfig,
    *,
    num_envs: int | None = None,
    stream: int = 0,
    seed_process: bool = False,
) -> EnvBase:
    """The env stack of one actor: ``num_envs`` grids sharing the layout drawn from
    ``config.seed``, with their own random stream ``stream`` (slips, starts) when ``stream > 0``.
    ``seed_process`` also seeds torch in the calling process from the seed and the stream: a
    collector worker's policy then samples the same actions in every run.

    Transforms, in order: compression, ``InitTracker``, option-state primer,
    ``OptionTermination``, and with ``collector.kind="multiasync"`` ``EnvRowIndex`` (rows
    ``stream * num_envs + b``, which tell the relabeller whose batch it gets). Picklable
    through ``functools.partial``, as multi-process collectors need. A flat agent
    (``agent.kind`` other than "hrl") gets the env without the compression and the option
    state: on Key-Door-Treasure the bare ``KeyDoorTreasureEnv``.
    """
    env_cfg, manager_cfg = config.env, config.manager
    num_envs = num_envs or env_cfg.num_envs
    if seed_process:
        torch.manual_seed(config.seed + _STREAM_SEED_STRIDE * (stream + 1))
    # MiniGrid's per-run layout fixes the start too, so every stream is the same grid there
    base_env = make_base_env(config, num_envs=num_envs, stream=stream)
    if env_cfg.name == "minigrid":
        return _with_task_transforms(config, base_env, task_shape(config).num_stages, stream)
    if env_cfg.name == "gym":
        num_stages = _gym_task_shape(base_env, env_cfg.id).num_stages
        return _with_task_transforms(config, base_env, num_stages, stream)
    if config.agent.kind != "hrl":
        return base_env
    transforms = Compose(
        make_compression(config),
        InitTracker(),
        option_state_primer(batch_size=(num_envs,)),
        OptionTermination(option_max_steps=manager_cfg.option_max_steps, gamma=manager_cfg.gamma),
    )
    if config.collector.kind == "multiasync":
        transforms.append(EnvRowIndex(first_row=stream * num_envs))
    return TransformedEnv(base_env, transforms)


# ---------------------------------------------------------------------------------- learner side
def make_agent(config: TrainConfig) -> Agent:
    """Registry, manager, workers and policy (on ``config.device``), plus the labellers."""
    manager_cfg = config.manager
    compression = make_compression(config)
    task = task_shape(config)
    registry = OptionRegistry(
        num_regions=compression.num_regions,
        capacity=manager_cfg.option_capacity(compression.num_regions, task.num_stages),
        num_stages=task.num_stages,
        num_events=task.num_stages,
    )
    manager = TabularManager(
        registry,
        alpha=manager_cfg.alpha,
        gamma=manager_cfg.gamma,
        epsilon_init=manager_cfg.epsilon_init,
        epsilon_decay=manager_cfg.epsilon_decay,
        epsilon_min=manager_cfg.epsilon_min,
        reference_update=manager_cfg.reference_update,
        credit_exploration=manager_cfg.credit_exploration,
    )
    # multi-process collectors share the weights' memory, whose shapes must never change
    storage = config.worker.option_storage
    if storage == "auto":
        storage = "on_demand" if config.collector.kind == "single" else "full"
    workers = OptionWorkers(
        registry,
        replace(config.worker, option_storage=storage),
        num_cells=compression.cells_per_region,
        num_actions=task.num_actions,
        in_features=worker_in_features(config),
    )
    policy = HierarchicalPolicy(manager, workers.actor).to(config.device)
    return Agent(
        registry=registry,
        manager=manager,
        workers=workers.to(config.device),
        policy=policy,
        discovery=OptionDiscovery(registry),
        worker_reward=WorkerReward(registry, rewards=make_option_rewards(config)),
    )


def worker_in_features(config: TrainConfig) -> int | None:
    """The width of the ``mlp`` workers' input: the features of ``config.worker.input_keys``
    in the env's observation spec, past its batch dims. ``None`` for the one-hot encoder,
    which the compression sizes."""
    if config.worker.encoder != "mlp":
        return None
    env = make_env(config, num_envs=1)
    spec = env.observation_spec
    env.close()
    available = list(spec.keys(True, True))
    features = 0
    for key in config.worker.input_keys:
        if key not in available:
            raise ValueError(
                f"worker.input_keys: {key!r} is not an observation of this env; available: "
                f"{sorted(map(str, available))}."
            )
        features += math.prod(spec[key].shape[spec.ndim :])
    return features


def make_option_rewards(config: TrainConfig) -> OptionRewards:
    """The end bonuses of ``config.manager``, shared by the worker reward and the relabeller."""
    manager_cfg = config.manager
    return OptionRewards(
        success=manager_cfg.success_reward,
        wrong_region=manager_cfg.wrong_region_reward,
        task_success=manager_cfg.task_reward,
    )


def make_losses(config: TrainConfig, agent: Agent) -> Losses:
    """A2C (GAE over option segments), SIL and the relabelled critic, as ``config.loss`` says."""
    loss_cfg, workers = config.loss, agent.workers
    return Losses(
        a2c=make_worker_a2c_loss(
            workers.actor,
            workers.value,
            gamma=loss_cfg.gamma,
            gae_lambda=loss_cfg.gae_lambda,
            entropy_coeff=loss_cfg.entropy_coeff,
            critic_coeff=loss_cfg.critic_coeff,
        ),
        sil=SILLoss(
            workers.actor,
            workers.value,
            policy_coeff=loss_cfg.sil_policy_coeff,
            value_coeff=loss_cfg.sil_value_coeff,
            functional=False,  # the networks are used as they are; no parameter copies needed
        ),
        critic=RelabeledValueLoss(
            workers.value, gamma=loss_cfg.gamma, critic_lambda=loss_cfg.critic_lambda
        ),
    )


def make_optimizer(config: TrainConfig, agent: Agent) -> torch.optim.Optimizer:
    # fused: one kernel for all parameter tensors (on CPU ~6x faster than the default loop)
    return torch.optim.Adam(
        agent.workers.parameters(), lr=config.loss.lr, eps=config.loss.adam_eps, fused=True
    )


def make_replay(
    config: TrainConfig, agent: Agent
) -> tuple[TensorDictReplayBuffer, OptionSegmentRelabeler]:
    """The prioritised SIL buffer and the relabeller that fills it."""
    buffer = make_sil_buffer(
        capacity=config.replay.capacity,
        batch_size=config.replay.batch_size,
        alpha=config.replay.alpha,
        beta=config.replay.beta,
        device=config.device,
    )
    relabeler = OptionSegmentRelabeler(
        agent.registry,
        option_max_steps=config.manager.option_max_steps,
        gamma=config.loss.gamma,
        rewards=make_option_rewards(config),
        worker_keys=agent.workers.actor.in_keys,
    )
    return buffer, relabeler


# ------------------------------------------------------------------------------------ collection
def make_collector(config: TrainConfig, policy: TensorDictModuleBase):
    """``config.collector.kind``: one process (``Collector``, which runs ``policy`` itself), or
    ``workers`` processes (``MultiSyncCollector``: one batch of all of them per iteration;
    ``MultiAsyncCollector``: each worker's batch as it comes). Every iteration yields
    ``[rows, discovery_steps]`` batches (a flat agent's: ``[rows, agent.steps_per_batch]``,
    with one process), which the trainer gathers into learning batches of
    ``steps_per_batch`` steps; multi-process workers keep their own copy of the
    weights (registry and Q-table included), replaced by ``collector.update_policy_weights_()``."""
    collector_cfg, num_envs = config.collector, config.env.num_envs
    # a flat agent's batch is one collected part (it has no options to discover between parts)
    flat = config.agent.kind != "hrl"
    steps = config.agent.steps_per_batch if flat else collector_cfg.discovery_steps
    common = {"total_frames": -1, "exploration_type": ExplorationType.RANDOM}
    if collector_cfg.kind == "single":
        env = make_env(config, num_envs=num_envs)
        return Collector(
            env,
            policy,
            frames_per_batch=num_envs * steps,
            track_traj_ids=False,  # nothing reads ("collector", "traj_ids"); ~8% of collection
            # a flat agent's actor carries no state across steps: it needs no InitTracker
            auto_register_policy_transforms=False,
            **common,
        )
    common |= {
        # one torch thread in the learner and in each worker: the networks are tiny
        "num_threads": 1,
        "num_sub_threads": 1,
        # workers act on their own copy of the weights, replaced only by
        # update_policy_weights_(): never a mix of two versions of the registry
        "weight_sync_schemes": {"policy": SharedMemWeightSyncScheme(atomic=True)},
    }
    workers = collector_cfg.workers
    per_worker = num_envs // workers
    factories = [
        partial(make_env, config, num_envs=per_worker, stream=index, seed_process=True)
        for index in range(workers)
    ]
    if collector_cfg.kind == "multisync":
        return MultiSyncCollector(
            factories, policy, frames_per_batch=num_envs * steps, cat_results=0, **common
        )
    return MultiAsyncCollector(factories, policy, frames_per_batch=per_worker * steps, **common)
