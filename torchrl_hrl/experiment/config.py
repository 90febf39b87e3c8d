"""Structured configuration of a training run; every field documented, every value checked.

This module holds the run-level groups (:class:`TrainConfig` and its manager, loss, replay,
collector, budget, logger and preflight groups; the transfer recipe's :class:`TransferRunConfig`
and :class:`TransferConfig`). The ``env`` group is an env family's class
(:mod:`torchrl_hrl.envs.family`: ``KDTEnvConfig``, ``MiniGridEnvConfig``, ``GymEnvConfig``, each
in its family's ``config.py``) and the ``agent`` group an agent kind's
(:mod:`torchrl_hrl.experiment.agents`); each documents and checks its own fields.

The dataclasses double as Hydra schemas (``recipes/train.py`` registers them,
``torchrl_hrl/experiment/cli/config_store.py``), so a misspelt key is refused by Hydra and a bad
value by ``__post_init__`` before anything is built. Defaults are the thesis's table 4.1 unless a
comment says otherwise (sources in ``docs/FIDELITY.md``).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

from torchrl_hrl.envs.family import EnvConfig, env_config_from_dict
from torchrl_hrl.envs.family import check as _check
from torchrl_hrl.envs.family import check_finite as _check_finite
from torchrl_hrl.envs.kdt.config import KDTEnvConfig
from torchrl_hrl.experiment.agents import AgentConfig, agent_config_from_dict
from torchrl_hrl.experiment.agents.hrl import HRLAgentConfig
from torchrl_hrl.options.manager import EpsilonSchedule, Exploration
from torchrl_hrl.options.registry import capacity_bound
from torchrl_hrl.options.workers import WorkerConfig

LOGGER_BACKENDS = ("csv", "tensorboard", "wandb", "none")
COLLECTOR_KINDS = ("single", "multisync", "multiasync")
DEVICE_TYPES = ("cpu", "cuda")
#: Config keys renamed since runs were saved, by group: old name -> new name.
RENAMED_KEYS = {"manager": {"task_reward": "task_success_reward"}}
SEED_LIMIT = 2**32  # numpy's and the env's seeds are unsigned 32-bit


@dataclass
class ManagerConfig:
    """The tabular manager, the option registry and the options' termination and rewards."""

    # options the registry can hold (fixed: shapes never change); None sizes it to the most this
    # env's rules can reveal (options.registry.capacity_bound, OptionRegistry's default): per
    # region one exploration and four navigation options, plus task options for each task event
    # (three on Key-Door-Treasure), each seen from at most three regions
    capacity: int | None = None
    alpha: float = 0.1  # SMDP Q-learning rate
    gamma: float = 0.9  # manager discount
    # how options are chosen when exploring (torchrl_hrl.options.Exploration): "epsilon", a
    # random option with probability epsilon on the clock of epsilon_schedule; "count", epsilon
    # per manager state from its own decision count and the state's least-tried option
    exploration: str = "epsilon"
    # what epsilon decays over under exploration="epsilon": "episodes" finished (the thesis),
    # "env_steps" or "decisions" (options completed); epsilon_decay is the factor per unit. The
    # clocks are buffers of TabularManager (so workers get them with the weights): the trainer
    # sets manager.episodes with manager.set_episodes and adds manager.env_steps with
    # manager.count_env_steps before every manager update, which counts the decisions; a
    # hand-built loop must do the same, or epsilon stays at epsilon_init
    epsilon_schedule: str = "episodes"
    epsilon_init: float = 0.995  # epsilon at clock 0 (and of a state never decided in)
    epsilon_decay: float = 0.95  # factor of epsilon per unit of epsilon_schedule
    epsilon_min: float = 0.005  # floor of epsilon (both explorations)
    # exploration="count": a state's epsilon is epsilon_init * exp(-count_lambda * decisions
    # taken in it), floored at epsilon_min
    count_lambda: float = 0.02
    option_max_steps: int = 6  # an option ends after this many steps ("steps per iteration")
    success_reward: float = 0.8  # worker reward for reaching the target region
    wrong_region_reward: float = -0.1  # worker reward for leaving into another region
    # worker reward for the task event a task option aims for (not episodes.csv's task_reward,
    # the task events an episode reached)
    task_success_reward: float = 1.0
    reference_update: bool = False  # reproduce the thesis code's SMDP update (docs/METHOD.md §3)
    # also credit an exploration option's outcome (a task event, a region entered) to the
    # discovered option that names it (TabularManager.completed_options; docs/FIDELITY.md)
    credit_exploration: bool = True

    def __post_init__(self) -> None:
        _check_finite(self, "manager")
        if self.capacity is not None:
            _check(self.capacity >= 1, "manager.capacity", "must be >= 1 or null", self.capacity)
        for name in ("alpha", "gamma", "epsilon_init", "epsilon_decay", "epsilon_min"):
            value = getattr(self, name)
            _check(0.0 <= value <= 1.0, f"manager.{name}", "must be in [0, 1]", value)
        for name, enum in (("exploration", Exploration), ("epsilon_schedule", EpsilonSchedule)):
            allowed = [member.value for member in enum]
            value = getattr(self, name)
            _check(value in allowed, f"manager.{name}", f"must be one of {allowed}", value)
        _check(self.count_lambda >= 0, "manager.count_lambda", "must be >= 0", self.count_lambda)
        _check(
            self.option_max_steps >= 1,
            "manager.option_max_steps",
            "must be >= 1",
            self.option_max_steps,
        )

    def option_capacity(self, num_regions: int, num_events: int = 3) -> int:
        """``capacity``, or the bound that ``capacity=None`` stands for."""
        if self.capacity is not None:
            return self.capacity
        return capacity_bound(num_regions, num_events)


@dataclass
class LossConfig:
    """Worker losses and their optimiser: A2C on the batch, SIL and the relabelled critic."""

    lr: float = 7e-4  # Adam learning rate of the workers
    adam_eps: float = 1e-8  # Adam epsilon ("numerical stability")
    max_grad_norm: float = 0.5  # gradient clipping per update (0 disables it); not in the thesis
    # worker discount; the thesis's 0.99 barely tells a 3-step from a 6-step route inside a
    # <= 6-step option (docs/FIDELITY.md has the measured effect), 0.9 does
    gamma: float = 0.9
    gae_lambda: float = 0.95  # GAE lambda of the A2C update (the thesis code used 1-step TD)
    # A2C entropy bonus; 0.001, not the usual 0.01 (docs/METHOD.md §5.1): training episodes act
    # by sampling the workers, and 0.01 keeps them visibly random (docs/FIDELITY.md has the
    # measured effect)
    entropy_coeff: float = 0.001
    critic_coeff: float = 0.5  # A2C value-loss weight
    sil_policy_coeff: float = 1.0  # SIL loss weight
    sil_value_coeff: float = 0.01  # SIL value loss weight
    sil_updates: int = 4  # SIL updates per collected batch
    critic_updates: int = 1  # relabelled critic updates per collected batch
    critic_lambda: float | None = None  # TD(lambda) for the relabelled critic; None = TD(0)

    def __post_init__(self) -> None:
        _check_finite(self, "loss")
        # above 1, Adam's first steps move the weights by more than their scale: the run diverges
        _check(0 < self.lr <= 1, "loss.lr", "must be in (0, 1]", self.lr)
        _check(0 < self.adam_eps <= 1, "loss.adam_eps", "must be in (0, 1]", self.adam_eps)
        _check(self.max_grad_norm >= 0, "loss.max_grad_norm", "must be >= 0", self.max_grad_norm)
        for name in ("gamma", "gae_lambda"):
            value = getattr(self, name)
            _check(0.0 <= value <= 1.0, f"loss.{name}", "must be in [0, 1]", value)
        for name in ("entropy_coeff", "critic_coeff", "sil_policy_coeff", "sil_value_coeff"):
            value = getattr(self, name)
            _check(value >= 0, f"loss.{name}", "must be >= 0", value)
        for name in ("sil_updates", "critic_updates"):
            value = getattr(self, name)
            _check(value >= 0, f"loss.{name}", "must be >= 0", value)
        if self.critic_lambda is not None:
            _check(
                0.0 <= self.critic_lambda <= 1.0,
                "loss.critic_lambda",
                "must be in [0, 1] or null",
                self.critic_lambda,
            )


@dataclass
class ReplayConfig:
    """The SIL replay buffer."""

    capacity: int = 10_000  # transitions
    batch_size: int = 512  # transitions per SIL / critic update
    alpha: float = 0.6  # priority exponent
    beta: float = 0.1  # importance-sampling correction ("bias correction")

    def __post_init__(self) -> None:
        _check_finite(self, "replay")
        _check(self.capacity >= 1, "replay.capacity", "must be >= 1", self.capacity)
        _check(self.batch_size >= 1, "replay.batch_size", "must be >= 1", self.batch_size)
        _check(self.alpha >= 0, "replay.alpha", "must be >= 0", self.alpha)
        _check(0.0 <= self.beta <= 1.0, "replay.beta", "must be in [0, 1]", self.beta)


@dataclass
class CollectorConfig:
    """The torchrl Collector driving the run."""

    # steps of every grid per collected batch (frames = num_envs * this), i.e. one round of
    # updates per this many steps; 4 rather than the thesis's 6 "steps per iteration"
    # (docs/FIDELITY.md has the measured effect)
    steps_per_batch: int = 4
    # "single" (one process; a resumed run continues exactly), "multisync" (workers processes,
    # one batch of all of them per update) or "multiasync" (each worker's batch as it comes;
    # not reproducible, and a worker whose batch waits over 1 s for the learner collects a new
    # one in its place: those frames are never seen, and the option steps cut off by it are
    # counted in the logged relabel_dropped_steps)
    kind: str = "single"
    workers: int = 2  # processes of a multi-process collector; must divide env.num_envs
    # steps of every grid between two option discoveries on the learner, dividing
    # steps_per_batch; None: 1 with kind=single (a new option is usable at the next step, as
    # when discovery ran inside the env step), steps_per_batch with the multi-process kinds
    # (each discovery costs a weight sync); multiasync needs steps_per_batch (its batches come
    # from one worker at a time)
    steps_per_discovery: int | None = None

    @property
    def discovery_steps(self) -> int:
        """:attr:`steps_per_discovery` with its default resolved."""
        if self.steps_per_discovery is not None:
            return self.steps_per_discovery
        return 1 if self.kind == "single" else self.steps_per_batch

    def unread_fields(self) -> dict[str, str]:
        """The fields that :attr:`kind` does not read, each with the kinds that do: the recipes
        refuse a command line that sets one (its default stays in the config, whose digest
        names the run directory, so a value set there would only rename the run)."""
        if self.kind == "single":
            return {"workers": "collector.kind=multisync or multiasync"}
        return {}

    def __post_init__(self) -> None:
        _check(
            self.steps_per_batch >= 1,
            "collector.steps_per_batch",
            "must be >= 1",
            self.steps_per_batch,
        )
        _check(
            self.kind in COLLECTOR_KINDS,
            "collector.kind",
            f"must be one of {COLLECTOR_KINDS}",
            self.kind,
        )
        _check(self.workers >= 1, "collector.workers", "must be >= 1", self.workers)
        if self.steps_per_discovery is not None:
            _check(
                self.steps_per_discovery >= 1
                and self.steps_per_batch % self.steps_per_discovery == 0,
                "collector.steps_per_discovery",
                f"must divide collector.steps_per_batch={self.steps_per_batch}",
                self.steps_per_discovery,
            )
            _check(
                self.kind != "multiasync" or self.steps_per_discovery == self.steps_per_batch,
                "collector.steps_per_discovery",
                "must equal collector.steps_per_batch with kind=multiasync",
                self.steps_per_discovery,
            )


@dataclass
class BudgetConfig:
    """A run's budget in env steps, besides its ``episodes``: whichever is spent first ends
    it, at the end of a collected batch. A flat agent's failed episodes are ``env.max_steps``
    long, so only an env-step budget compares agents fairly."""

    env_steps: int | None = None  # None: no env-step budget

    def __post_init__(self) -> None:
        if self.env_steps is not None:
            _check(self.env_steps >= 1, "budget.env_steps", "must be >= 1 or null", self.env_steps)


@dataclass
class LoggerConfig:
    """Where figures go besides ``episodes.csv`` and ``summary.json``."""

    backend: str = "csv"  # "csv", "tensorboard", "wandb" or "none"
    project: str = "torchrl-hrl"  # wandb project
    progress: bool = True  # tqdm progress bar over episodes

    def __post_init__(self) -> None:
        _check(
            self.backend in LOGGER_BACKENDS,
            "logger.backend",
            f"must be one of {LOGGER_BACKENDS}",
            self.backend,
        )


@dataclass
class PreflightConfig:
    """How much the check of a run against this machine lets through
    (torchrl_hrl/experiment/preflight.py). It changes nothing a run computes, so it is in no
    run directory's digest."""

    # refuse a run whose first episode is estimated to end later than this many seconds after
    # it starts (its tables and workers built, then the batches until env.max_steps); raise it
    # for a run known to start slowly on this machine; null: no time estimate
    first_episode_s: float | None = 120.0

    def __post_init__(self) -> None:
        _check_finite(self, "preflight")
        if self.first_episode_s is not None:
            _check(
                self.first_episode_s > 0,
                "preflight.first_episode_s",
                "must be > 0 or null",
                self.first_episode_s,
            )


@dataclass
class TrainConfig:
    """A whole run."""

    # the env family's config (torchrl_hrl.envs.family.EnvConfig: KDTEnvConfig, MiniGridEnvConfig,
    # GymEnvConfig, or a registered family of your own); the env= option picks it
    env: EnvConfig = field(default_factory=KDTEnvConfig)
    worker: WorkerConfig = field(default_factory=WorkerConfig)
    manager: ManagerConfig = field(default_factory=ManagerConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    replay: ReplayConfig = field(default_factory=ReplayConfig)
    collector: CollectorConfig = field(default_factory=CollectorConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    # what learns (torchrl_hrl.experiment.agents: HRLAgentConfig, FlatPPOConfig, FlatSILConfig);
    # the agent= option picks it
    agent: AgentConfig = field(default_factory=HRLAgentConfig)
    budget: BudgetConfig = field(default_factory=BudgetConfig)
    preflight: PreflightConfig = field(default_factory=PreflightConfig)
    seed: int = 0  # seeds torch and the env (the layout is drawn from it)
    # the run stops after exactly this many finished episodes (or at budget.env_steps); null:
    # no episode budget, budget.env_steps ends the run
    episodes: int | None = 1000
    checkpoint_every: int = 250  # episodes between checkpoints (and one at the end); 0 = end only
    resume: str | None = None  # a run directory to continue
    # replace the run already in the run directory (without it, such a directory is refused)
    overwrite: bool = False
    device: str = "cpu"  # torch device of env, networks and buffer: "cpu", "cuda" or "cuda:N"

    def __post_init__(self) -> None:
        _check(0 <= self.seed < SEED_LIMIT, "seed", f"must be in [0, {SEED_LIMIT - 1}]", self.seed)
        if self.episodes is None:
            _check(
                self.budget.env_steps is not None,
                "episodes",
                "may be null only with a budget.env_steps",
                self.episodes,
            )
        else:
            _check(self.episodes >= 1, "episodes", "must be >= 1 or null", self.episodes)
        # what this agent kind does not read or cannot run with (its own module says)
        self.agent.check_run(self)
        device_type, _, index = self.device.partition(":")
        _check(
            device_type in DEVICE_TYPES and (not index or index.isdigit()),
            "device",
            f"must be one of {DEVICE_TYPES}, optionally with ':<index>'",
            self.device,
        )
        _check(
            not (self.resume is not None and self.overwrite),
            "overwrite",
            "cannot be combined with resume",
            self.overwrite,
        )
        if self.collector.kind != "single":
            _check(
                self.env.num_envs % self.collector.workers == 0,
                "collector.workers",
                f"must divide env.num_envs={self.env.num_envs} (each worker steps as many grids)",
                self.collector.workers,
            )
            _check(
                self.worker.option_storage != "on_demand",
                "worker.option_storage",
                f"must be 'auto' or 'full' with collector.kind={self.collector.kind} (the "
                "workers' processes map the weights' shared memory, whose size is fixed)",
                self.worker.option_storage,
            )
        _check(
            self.checkpoint_every >= 0, "checkpoint_every", "must be >= 0", self.checkpoint_every
        )

    def train_config(self) -> TrainConfig:
        """The :class:`TrainConfig` part of a recipe's config (:class:`TrainRunConfig`,
        :class:`TransferRunConfig`): every field but the recipe's own."""
        return TrainConfig(**{item.name: getattr(self, item.name) for item in fields(TrainConfig)})

    @classmethod
    def from_dict(cls, data: dict) -> TrainConfig:
        """Rebuild a config from ``dataclasses.asdict`` output (e.g. a checkpoint's copy): the
        env family by ``env.name`` and the agent kind by ``agent.kind`` through their registries
        (a config saved before the families were split loads too)."""
        groups = {
            "env": env_config_from_dict,
            "worker": WorkerConfig,
            "manager": ManagerConfig,
            "loss": LossConfig,
            "replay": ReplayConfig,
            "collector": CollectorConfig,
            "logger": LoggerConfig,
            "agent": agent_config_from_dict,
            "budget": BudgetConfig,
            "preflight": PreflightConfig,
        }
        data = {  # keys renamed since a config was saved: the old name loads as the new
            group: {RENAMED_KEYS.get(group, {}).get(k, k): v for k, v in values.items()}
            if isinstance(values, dict)
            else values
            for group, values in data.items()
        }
        unknown = set(data) - {f for f in cls.__dataclass_fields__}
        if unknown:
            raise ValueError(f"unknown config keys {sorted(unknown)}")
        values = {
            k: (groups[k](v) if k in ("env", "agent") else groups[k](**v)) if k in groups else v
            for k, v in data.items()
        }
        return cls(**values)


@dataclass
class TransferConfig:
    """What each task of a transfer run (:func:`~torchrl_hrl.experiment.transfer.run_transfer`)
    takes over from the learner of the task before it; the rest is built fresh, as a run of
    its own would be. The defaults are the protocol of Steccanella et al. 2020: everything
    but the manager. Options, networks, optimiser state and SIL transitions are all indexed by
    option id, so only ``keep_registry`` (the ids) makes them mean the same options."""

    # the option registry: ids, kinds and targets, every task option (and without
    # keep_navigation every navigation option) dormant, never offered, until the new task
    # observes it again (OptionRegistry.make_dormant)
    keep_registry: bool = True
    keep_networks: bool = True  # the workers' weights (every option's policy and value)
    keep_optimizer: bool = True  # the workers' Adam state
    keep_buffer: bool = True  # the SIL buffer: its transitions and their priorities
    # the manager's Q-table and its epsilon schedule (continued from the episodes of the tasks
    # before); false: a zero Q-table and epsilon from epsilon_init
    keep_manager: bool = False
    # the kept navigation options stay available from the new task's first step (only the task
    # options go dormant): a new task keeps the walls, so a move between two regions is the
    # same move; false (every kept option dormant) was the default before it was measured
    # (docs/RESULTS.md, "Navigation kept awake"). Needs keep_registry
    keep_navigation: bool = True
    # the gymnasium ids of the tasks of a transfer run with env=gym, one per task (they must share
    # the observation env.compression reads); the grid families' tasks are env.task + i *
    # task_stride, and this stays []
    env_ids: list[str] = field(default_factory=list)
    # the map files of the tasks of a transfer run with env=kdt, one per task (env.map stays
    # null): they must have the same walls (a door may move along them) and the same number of
    # regions; key, door, starts and treasure may move. []: the drawn tasks env.task + i *
    # task_stride
    maps: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        if not self.keep_registry:
            for name in ("keep_networks", "keep_optimizer", "keep_buffer", "keep_navigation"):
                _check(
                    not getattr(self, name),
                    f"transfer.{name}",
                    "needs transfer.keep_registry=true (without the registry the option ids of "
                    "the task before name other options)",
                    getattr(self, name),
                )


def check_transfer(
    config: TrainConfig,
    tasks: int,
    task_stride: int = 1,
    env_ids: list[str] | None = None,
    maps: list[str] | None = None,
) -> list[EnvConfig]:
    """The env of each of the ``tasks`` tasks of a transfer run of ``config`` (the env family
    names them: :meth:`~torchrl_hrl.envs.family.EnvConfig.task_envs`); ``ValueError`` (one
    line, naming the key) when the family cannot name its tasks or the agent kind does not
    transfer."""
    _check(tasks >= 2, "tasks", "must be >= 2 (a transfer run is a sequence of tasks)", tasks)
    envs = config.env.task_envs(tasks, task_stride, list(env_ids or []), list(maps or []))
    config.agent.check_transfer()
    return envs


@dataclass
class TransferRunConfig(TrainConfig):
    """The transfer recipe's config (``recipes/transfer.py``): a :class:`TrainConfig` for every
    task (on the grid families ``env.task`` is the first task and the i-th is ``env.task + i *
    task_stride``; on env=gym the i-th is ``transfer.env_ids[i]``, on env=kdt with maps the
    map ``transfer.maps[i]``), the number of tasks and the
    :class:`TransferConfig` switches."""

    tasks: int = 3  # tasks of the world, trained one after the other from env.task on
    # the i-th task of the run is env.task + i * task_stride; 0 trains the first task again and
    # again, so a kept learner meets the task it learnt: the most transfer can save
    task_stride: int = 1
    transfer: TransferConfig = field(default_factory=TransferConfig)

    def __post_init__(self) -> None:
        super().__post_init__()
        _check(self.task_stride >= 0, "task_stride", "must be >= 0", self.task_stride)
        check_transfer(
            self, self.tasks, self.task_stride, self.transfer.env_ids, self.transfer.maps
        )


@dataclass
class TrainRunConfig(TrainConfig):
    """The train recipe's config (``recipes/train.py``): a :class:`TrainConfig`, and the seeds of
    a seed group (:mod:`~torchrl_hrl.experiment.seed_group`)."""

    # train one run per seed in this one process, each in <run dir>/seed<k>/ with its own
    # episodes.csv, summary.json and checkpoint (seed is then unread: the command line refuses
    # it beside seeds); null: one run of seed
    seeds: list[int] | None = None
    # how a seed group trains: "in_turn" (one run after another, each exactly its run alone) or
    # "batched" (all at once through one learner, torchrl_hrl/experiment/batched_group.py:
    # agent=hrl on Key-Door-Treasure's drawn worlds, collector.kind=single); read with seeds
    seed_group: str = "in_turn"

    def __post_init__(self) -> None:
        super().__post_init__()
        _check(
            self.seed_group in ("in_turn", "batched"),
            "seed_group",
            "must be 'in_turn' or 'batched'",
            self.seed_group,
        )
        if self.seeds is None:
            _check(
                self.seed_group == "in_turn" or self.resume is not None,
                "seed_group",
                "is read only with seeds=[...] or resume=<group dir> (a single run is no group)",
                self.seed_group,
            )
            return
        _check(len(self.seeds) >= 1, "seeds", "must name at least one seed, or be null", self.seeds)
        _check(
            len(set(self.seeds)) == len(self.seeds), "seeds", "must not repeat a seed", self.seeds
        )
        for seed in self.seeds:
            _check(0 <= seed < SEED_LIMIT, "seeds", f"must be in [0, {SEED_LIMIT - 1}]", seed)
