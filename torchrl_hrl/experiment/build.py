"""Factories of a run's parts from a :class:`TrainConfig`: env, agent, losses, replay, collector.

The env side (:func:`make_env`) holds no learner state: the base env, the compression, torchrl's
``InitTracker``, the option-state primer and the stateless ``OptionTermination``. Everything
that learns or discovers (:func:`make_agent`) lives in the learner process; a multi-process
collector (:func:`make_collector`) builds one env per worker from :func:`make_env` and receives
the registry, the Q-table and the worker networks as policy weights.
"""

from __future__ import annotations

import math
from dataclasses import replace
from functools import partial

import torch
from tensordict.nn import TensorDictModuleBase
from torchrl.collectors import Collector, MultiAsyncCollector, MultiSyncCollector
from torchrl.data import Composite, TensorDictReplayBuffer
from torchrl.envs import Compose, EnvBase, InitTracker, TransformedEnv
from torchrl.envs.utils import ExplorationType
from torchrl.weight_update import SharedMemWeightSyncScheme

from torchrl_hrl.compression.base import StateCompression
from torchrl_hrl.data import OptionSegmentRelabeler, make_sil_buffer
from torchrl_hrl.envs import EnvRowIndex
from torchrl_hrl.envs.family import TaskShape, stream_seed
from torchrl_hrl.experiment.acting_state import WorkerCollector
from torchrl_hrl.experiment.config import TrainConfig
from torchrl_hrl.experiment.hooks import ignore_stop_signals, stop_signals_held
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


# ------------------------------------------------------------------------------------ env side
# What each env family builds and says is a method of its config (torchrl_hrl.envs.family); these
# read it off ``config.env`` with the run's seed and device.
def task_shape(config: TrainConfig) -> TaskShape:
    """The stages and actions of ``config.env``'s task."""
    return config.env.task_shape(seed=config.seed, device=config.device)


def most_task_reward(config: TrainConfig) -> int:
    """The most task reward of an episode of ``config.env``'s task, as the episode log counts
    it (the final stage plus the goal): its number of task events (3 on Key-Door-Treasure, 1 on
    FourRooms)."""
    return config.env.most_task_reward(seed=config.seed, device=config.device)


def grid_size(config: TrainConfig) -> tuple[int, int]:
    """``(width, height)`` of ``config.env``'s grid."""
    return config.env.grid_size()


def make_compression(config: TrainConfig) -> StateCompression:
    """The compression of ``config.env`` (stateless; kmeans / graph read the partition their
    warm-up fitted, ``env.regions``)."""
    return config.env.make_compression(seed=config.seed)


def make_base_env(config: TrainConfig, *, num_envs: int, stream: int = 0) -> EnvBase:
    """The bare env of ``config.env`` without any transform: ``num_envs`` grids of the world of
    ``config.seed``; ``stream > 0`` gives them the random stream ``stream_seed(config.seed,
    stream)`` of slips and starts where the family has one. The warm-up of a fitted compression
    walks it."""
    return config.env.make_base_env(
        num_envs=num_envs, seed=config.seed, device=config.device, stream=stream
    )


def make_env(
    config: TrainConfig,
    *,
    num_envs: int | None = None,
    stream: int = 0,
    seed_process: bool = False,
    compression: StateCompression | None = None,
    base_env: EnvBase | None = None,
) -> EnvBase:
    """The env stack of one actor: ``num_envs`` grids in the world of ``config.seed``, with
    their own random stream ``stream`` (slips, starts) when ``stream > 0``; ``base_env``: the
    grids to stack on instead (a batched seed group's: every run's grids side by side).
    ``seed_process`` also seeds torch in the calling process from the seed and the stream: a
    collector worker's policy then samples the same actions in every run. ``compression``:
    the one to put in the stack (built from ``config`` when ``None``; one instance belongs to
    one stack).

    Transforms, in order: compression, the family's task transforms
    (:meth:`~torchrl_hrl.envs.family.EnvConfig.task_transforms`: none on Key-Door-Treasure),
    ``InitTracker``, option-state primer, ``OptionTermination``, and with
    ``collector.kind="multiasync"`` ``EnvRowIndex`` (rows ``stream * num_envs + b``, which tell
    the relabeller whose batch it gets). Picklable through ``functools.partial``, as
    multi-process collectors need. An agent without options (the flat baselines) gets the env
    without the compression and the option state: the bare base env when the family adds no
    task transforms.
    """
    manager_cfg = config.manager
    num_envs = num_envs or config.env.num_envs
    if seed_process:
        # a collector worker's own torch stream (the learner process is seeded once, in
        # HRLTrainer.from_config); kept so that a worker's actions are the same in every run
        torch.manual_seed(stream_seed(config.seed, stream + 1))
    if base_env is None:
        base_env = make_base_env(config, num_envs=num_envs, stream=stream)
    options = config.agent.uses_options
    transforms = []
    if options:
        transforms.append(make_compression(config) if compression is None else compression)
    transforms += config.env.task_transforms(base_env)
    if not options:
        return TransformedEnv(base_env, Compose(*transforms)) if transforms else base_env
    transforms.append(InitTracker())
    transforms.append(option_state_primer(batch_size=base_env.batch_size))
    transforms.append(
        OptionTermination(option_max_steps=manager_cfg.option_max_steps, gamma=manager_cfg.gamma)
    )
    if config.collector.kind == "multiasync":
        transforms.append(EnvRowIndex(first_row=stream * num_envs))
    return TransformedEnv(base_env, Compose(*transforms))


# ---------------------------------------------------------------------------------- learner side
def make_agent(
    config: TrainConfig,
    compression: StateCompression | None = None,
    spec: Composite | None = None,
    *,
    runs: int = 1,
) -> Agent:
    """Registry, manager, workers and policy (on ``config.device``), plus the labellers, sized
    by ``compression`` (built from ``config`` when ``None``) and the env stack's observation
    ``spec`` (read off a stack of its own when ``None``; only ``mlp`` workers read it).
    ``runs``: independent runs whose regions the compression numbers apart (a batched seed
    group, :mod:`torchrl_hrl.runs`): the manager keeps a clock per run and discovery a world
    per run."""
    manager_cfg = config.manager
    compression = make_compression(config) if compression is None else compression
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
        exploration=manager_cfg.exploration,
        epsilon_schedule=manager_cfg.epsilon_schedule,
        count_lambda=manager_cfg.count_lambda,
        runs=runs,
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
        in_features=worker_in_features(config, spec),
    )
    policy = HierarchicalPolicy(manager, workers.actor).to(config.device)
    return Agent(
        registry=registry,
        manager=manager,
        workers=workers.to(config.device),
        policy=policy,
        discovery=OptionDiscovery(registry, runs=runs),
        worker_reward=WorkerReward(registry, rewards=make_option_rewards(config)),
    )


def observation_spec(config: TrainConfig) -> Composite:
    """The observation spec of ``config``'s env stack, read off a one-grid stack built for it
    (when the run's own stack is not built yet)."""
    env = make_env(config, num_envs=1)
    spec = env.observation_spec
    env.close()
    return spec


def worker_in_features(config: TrainConfig, spec: Composite | None = None) -> int | None:
    """The width of the ``mlp`` workers' input: the features of ``config.worker.input_keys``
    in the env's observation spec ``spec`` (:func:`observation_spec` when ``None``), past its
    batch dims. ``None`` for the one-hot encoder, which the compression sizes."""
    if config.worker.encoder != "mlp":
        return None
    spec = observation_spec(config) if spec is None else spec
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
        task_success=manager_cfg.task_success_reward,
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
    """The workers' Adam (:meth:`~torchrl_hrl.options.OptionWorkers.make_optimizer`)."""
    return agent.workers.make_optimizer(lr=config.loss.lr, eps=config.loss.adam_eps)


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
    return buffer, make_relabeler(config, agent)


def make_relabeler(config: TrainConfig, agent: Agent) -> OptionSegmentRelabeler:
    """The relabeller that cuts collected batches into the SIL buffer's option segments."""
    return OptionSegmentRelabeler(
        agent.registry,
        option_max_steps=config.manager.option_max_steps,
        gamma=config.loss.gamma,
        rewards=make_option_rewards(config),
        worker_keys=agent.workers.actor.in_keys,
    )


# ------------------------------------------------------------------------------------ collection
def make_collector(
    config: TrainConfig,
    policy: TensorDictModuleBase,
    *,
    compression: StateCompression | None = None,
    env: EnvBase | None = None,
):
    """``config.collector.kind``: one process (``Collector``, which runs ``policy`` itself), or
    ``workers`` processes (``MultiSyncCollector``: one batch of all of them per iteration;
    ``MultiAsyncCollector``: each worker's batch as it comes). Every iteration yields
    ``[rows, discovery_steps]`` batches (a flat agent's: ``[rows, agent.steps_per_batch]``,
    with one process), which the trainer gathers into learning batches of
    ``steps_per_batch`` steps; multi-process workers keep their own copy of the
    weights (registry and Q-table included), replaced by ``collector.update_policy_weights_()``.
    ``env``: the one-process collector's env stack when it is built already (the run's, whose
    spec sized the learner), else ``compression``: what that stack compresses with (the agent's,
    so the run builds one); the workers of the multi-process kinds build their own, and leave
    SIGINT and SIGTERM to the learner (:func:`~torchrl_hrl.experiment.hooks.ignore_stop_signals`),
    which stops at the next batch with a checkpoint."""
    collector_cfg, num_envs = config.collector, config.env.num_envs
    # a flat agent's batch is one collected part (it has no options to discover between parts)
    steps = config.agent.collected_steps(config)
    common = {"total_frames": -1, "exploration_type": ExplorationType.RANDOM}
    if collector_cfg.kind == "single":
        if env is None:
            env = make_env(config, num_envs=num_envs, compression=compression)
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
        # SIGINT and SIGTERM are the learner's: it checkpoints at the next batch and shuts the
        # workers down (a Ctrl-C reaches every process of the group)
        "init_fn": ignore_stop_signals,
    }
    workers = collector_cfg.workers
    per_worker = num_envs // workers
    factories = [
        partial(make_env, config, num_envs=per_worker, stream=index, seed_process=True)
        for index in range(workers)
    ]
    with stop_signals_held():  # the workers start with the signals blocked
        if collector_cfg.kind == "multisync":
            return MultiSyncCollector(
                factories,
                policy,
                frames_per_batch=num_envs * steps,
                cat_results=0,
                # its workers' state_dict() holds their running episodes (an exact resume)
                collector_class=WorkerCollector,
                **common,
            )
        return MultiAsyncCollector(factories, policy, frames_per_batch=per_worker * steps, **common)
