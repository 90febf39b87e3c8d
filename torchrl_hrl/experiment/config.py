"""Structured configuration of a training run; every field documented, every value checked.

The dataclasses double as Hydra schemas (``recipes/train.py`` registers them), so a misspelt key
is refused by Hydra and a bad value by ``__post_init__`` before anything is built. Defaults are
the thesis's table 4.1 unless a comment says otherwise (sources in ``docs/FIDELITY.md``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

from torchrl_hrl.options.workers import WorkerConfig

LOGGER_BACKENDS = ("csv", "tensorboard", "wandb", "none")
COLLECTOR_KINDS = ("single", "multisync", "multiasync")
COMPRESSIONS = ("tiles", "connected", "kmeans", "graph")
#: The compressions fitted from a warm-up walk (torchrl_hrl.experiment.warmup) rather than drawn.
FITTED_COMPRESSIONS = ("kmeans", "graph")
ENV_NAMES = ("kdt", "minigrid", "gym")
REWARDS = ("progress", "native")
# MiniGrid's Actions by name, in its order (tests check them against minigrid; not imported here:
# minigrid costs a quarter second to import)
MINIGRID_ACTION_NAMES = ("left", "right", "forward", "pickup", "drop", "toggle", "done")
# The MiniGrid ids with tasks (the envs of torchrl_hrl.envs.minigrid.env.TASK_ENVS; tests check
# them against minigrid's registry)
MINIGRID_TASK_IDS = ("MiniGrid-FourRooms-v0",)
DEVICE_TYPES = ("cpu", "cuda")
AGENT_KINDS = ("hrl", "flat_ppo", "flat_sil")
SEED_LIMIT = 2**32  # numpy's and the env's seeds are unsigned 32-bit


def _check(condition: bool, key: str, message: str, value: object) -> None:
    if not condition:
        raise ValueError(f"{key} {message}, got {value!r}")


#: The largest float32, ``torch.finfo(torch.float32).max``: the rewards, rates and factors of a
#: config are used in float32 tensors, where a larger value is inf.
FLOAT32_MAX = 3.4028234663852886e38


def _check_finite(group: object, prefix: str) -> None:
    """Every float field of a config group is a finite number, and one float32 holds (nan and
    inf pass range checks written as comparisons only half the time, so they are refused
    first; 1e39 is inf in the tensors it is used in)."""
    for item in fields(group):
        value = getattr(group, item.name)
        if isinstance(value, float):
            _check(
                math.isfinite(value) and abs(value) <= FLOAT32_MAX,
                f"{prefix}.{item.name}",
                f"must be a finite number within float32's range (|value| <= {FLOAT32_MAX:.4g})",
                value,
            )


def _check_unchanged(group: object, default: object, prefix: str, kind: str) -> None:
    """Every field of ``group`` at its ``default``: a group that ``agent.kind`` does not read."""
    for item in fields(group):
        value = getattr(group, item.name)
        _check(
            value == getattr(default, item.name),
            f"{prefix}.{item.name}",
            f"is not read with agent.kind={kind} (its settings are agent.*); it must stay "
            f"{getattr(default, item.name)!r}",
            value,
        )


@dataclass
class EnvConfig:
    """The grids (Key-Door-Treasure, a MiniGrid task, or any gymnasium env) and their
    compression."""

    # "kdt": the package's Key-Door-Treasure grid; "minigrid": the MiniGrid task `id` through
    # torchrl_hrl.envs.minigrid.env (its own grid size; "connected" needs layout=per_run);
    # "gym": the gymnasium env `id` ("module:Id" imports module first), whose Dict observation
    # holds the compression's inputs and an integer `stage` (docs/ARCHITECTURE.md, "Your own
    # environment"). slip, interaction, fixed_start, bump_penalty and keep_door are
    # Key-Door-Treasure's: with another env they stay at their defaults; so does task, but for
    # the MiniGrid ids of MINIGRID_TASK_IDS
    name: str = "kdt"
    id: str = "MiniGrid-DoorKey-8x8-v0"  # the env id, read with name=minigrid and name=gym
    size: int = 8  # grid side, outer wall included (8 and 16 in the thesis); kdt only
    # side of a compression block; with "connected" on kdt it must divide size, otherwise a
    # ragged last row / column of blocks are regions of their own
    region_size: int = 4
    # "tiles": the thesis's k x k blocks; "connected": each block cut into its connected parts
    # (torchrl_hrl.compression.ConnectedRegionCompression; on MiniGrid
    # minigrid_compression.connected_oriented_tiling), so a region never holds cells that cannot
    # reach each other inside it; with name=gym "module:function", a function of no arguments
    # returning the env's torchrl_hrl.compression.StateCompression; "kmeans" / "graph": regions
    # fitted on the cells and moves of a warm-up of random walks before the learner is built
    # (torchrl_hrl.compression.KMeansCompression, TransitionGraphCompression; kdt and minigrid,
    # layout=per_run), each cut into its connected parts
    compression: str = "connected"
    # k of env.compression=kmeans; null: the visited cells / env.region_cells, rounded up
    kmeans_k: int | None = None
    # target region size in cells of env.compression=graph (and of kmeans with kmeans_k null)
    region_cells: int = 16
    # env.compression=kmeans|graph: uniformly random steps every grid walks in the warm-up; the
    # warm-up's num_envs * warmup_steps env steps and its episodes count in the run's own
    warmup_steps: int = 200
    # the fitted partition of kmeans / graph: a region per cell, row-major over the grid, -1 on
    # walls; empty: fitted by the run's warm-up, which writes it here, so the run's saved
    # config rebuilds the same regions (resumes, collector workers, evaluation)
    regions: list[int] = field(default_factory=list)
    num_envs: int = 16  # grids stepped in parallel, all sharing one layout (thesis: one grid)
    slip: float = 0.2  # probability of a uniformly random executed action
    max_steps: int = 300  # episode truncation
    interaction: str = "contact"  # "contact" or "explicit" (pickup / toggle actions)
    layout: str = "per_run"  # "per_run" (drawn from the seed) or "per_episode"
    fixed_start: bool = False  # keep the start cell of the layout for every episode
    bump_penalty: float = 0.0  # reward subtracted for a blocked move
    # "progress" pays +1 per new sub-goal and at the goal (torchrl_hrl.envs.gym.ProgressReward; the
    # env must observe `progress`), as Key-Door-Treasure does; "native": the env's own reward
    # (MiniGrid's 1 - 0.9 * steps / max_steps at the goal); kdt is always "progress"
    reward: str = "progress"
    # kdt: task K of the seed's world (torchrl_hrl.envs.kdt.KeyDoorTreasureEnv, "Tasks": the wall
    # column drawn from the seed, door, key and goal from the seed and K); minigrid (the ids of
    # MINIGRID_TASK_IDS): walls and start from the seed, the goal from the seed and K
    # (torchrl_hrl.envs.minigrid.env.task_goal); null: the seed's one layout as the env draws it
    task: int | None = None
    keep_door: bool = False  # kdt with a task: every task keeps task 0's door row
    # minigrid: the actions the agent may take, by name (torchrl_hrl.envs.minigrid.env.
    # MiniGridActionSubset); empty: all seven of MINIGRID_ACTION_NAMES
    actions: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        _check_finite(self, "env")
        _check(self.name in ENV_NAMES, "env.name", f"must be one of {ENV_NAMES}", self.name)
        if self.name == "gym":
            _check(
                ":" in self.compression,
                "env.compression",
                "must be 'module:function' with env.name=gym (a function returning the env's "
                "StateCompression)",
                self.compression,
            )
        _check(
            self.name == "minigrid" or not self.actions,
            "env.actions",
            "is a MiniGrid setting; with another env it must stay []",
            self.actions,
        )
        _check(
            all(a in MINIGRID_ACTION_NAMES for a in self.actions)
            and len(set(self.actions)) == len(self.actions),
            "env.actions",
            f"must be distinct names out of {MINIGRID_ACTION_NAMES}",
            self.actions,
        )
        if self.name == "minigrid":
            _check(
                self.compression == "tiles" or self.layout == "per_run",
                "env.compression",
                "must be 'tiles' with env.layout=per_episode (the connected parts are cut along "
                "the walls of the run's one layout)",
                self.compression,
            )
        self._check_fitted_compression()
        if self.task is not None:
            _check(self.task >= 0, "env.task", "must be >= 0 or null", self.task)
            _check(
                self.layout == "per_run",
                "env.layout",
                "must be 'per_run' with an env.task (a task is one layout of the seed's world)",
                self.layout,
            )
        _check(
            self.task is not None or not self.keep_door,
            "env.keep_door",
            "needs an env.task (it keeps task 0's door row for every task)",
            self.keep_door,
        )
        _check(
            self.task is None or self.name != "minigrid" or self.id in MINIGRID_TASK_IDS,
            "env.task",
            f"is not supported by env.id={self.id}: it has no tasks (its walls and goal are drawn "
            f"together; MiniGrid ids with tasks: {', '.join(MINIGRID_TASK_IDS)})",
            self.task,
        )
        if self.name != "kdt":
            defaults = EnvConfig()
            settings = ("slip", "interaction", "fixed_start", "bump_penalty", "keep_door")
            for key in settings + (() if self.name == "minigrid" else ("task",)):
                _check(
                    getattr(self, key) == getattr(defaults, key),
                    f"env.{key}",
                    f"is a Key-Door-Treasure setting; with env.name={self.name} it must stay "
                    f"{getattr(defaults, key)!r}",
                    getattr(self, key),
                )
        _check(
            self.reward in REWARDS,
            "env.reward",
            f"must be one of {REWARDS}",
            self.reward,
        )
        _check(
            self.name != "kdt" or self.reward == "progress",
            "env.reward",
            "must be 'progress' with env.name=kdt (its own reward already pays per sub-goal)",
            self.reward,
        )
        _check(self.size >= 5, "env.size", "must be >= 5", self.size)
        _check(self.region_size >= 1, "env.region_size", "must be >= 1", self.region_size)
        _check(
            self.compression != "connected"
            or self.name != "kdt"
            or self.size % self.region_size == 0,
            "env.region_size",
            f"must divide env.size={self.size} with env.compression='connected' (allowed: "
            f"{[d for d in range(1, self.size + 1) if self.size % d == 0]})",
            self.region_size,
        )
        _check(
            self.compression in COMPRESSIONS or self.name == "gym",
            "env.compression",
            f"must be one of {COMPRESSIONS}",
            self.compression,
        )
        _check(self.num_envs >= 1, "env.num_envs", "must be >= 1", self.num_envs)
        _check(0.0 <= self.slip <= 1.0, "env.slip", "must be in [0, 1]", self.slip)
        _check(self.max_steps >= 1, "env.max_steps", "must be >= 1", self.max_steps)
        _check(
            self.interaction in ("contact", "explicit"),
            "env.interaction",
            "must be 'contact' or 'explicit'",
            self.interaction,
        )
        _check(
            self.layout in ("per_run", "per_episode"),
            "env.layout",
            "must be 'per_run' or 'per_episode'",
            self.layout,
        )
        _check(self.bump_penalty >= 0, "env.bump_penalty", "must be >= 0", self.bump_penalty)

    def _check_fitted_compression(self) -> None:
        """The settings of env.compression=kmeans|graph, and only with them."""
        fitted = self.compression in FITTED_COMPRESSIONS
        if fitted:
            _check(
                self.layout == "per_run",
                "env.layout",
                f"must be 'per_run' with env.compression={self.compression} (the regions are "
                "fitted on the run's one layout)",
                self.layout,
            )
        _check(
            self.compression == "kmeans" or self.kmeans_k is None,
            "env.kmeans_k",
            "is read only with env.compression=kmeans; it must stay null",
            self.kmeans_k,
        )
        _check(
            self.kmeans_k is None or self.kmeans_k >= 1,
            "env.kmeans_k",
            "must be >= 1 or null",
            self.kmeans_k,
        )
        _check(self.region_cells >= 1, "env.region_cells", "must be >= 1", self.region_cells)
        _check(self.warmup_steps >= 1, "env.warmup_steps", "must be >= 1", self.warmup_steps)
        _check(
            fitted or not self.regions,
            "env.regions",
            f"is the fitted partition of env.compression={FITTED_COMPRESSIONS}; with "
            f"{self.compression!r} it must stay []",
            self.regions if len(self.regions) <= 8 else f"[{len(self.regions)} values]",
        )
        _check(
            all(isinstance(r, int) and r >= -1 for r in self.regions),
            "env.regions",
            "must hold region ids >= 0 and -1 for walls",
            sorted(set(self.regions))[:8],
        )


@dataclass
class ManagerConfig:
    """The tabular manager, the option registry and the options' termination and rewards."""

    # options the registry can hold (fixed: shapes never change); None sizes it to the most this
    # env's rules can reveal: per region one exploration and four navigation options, plus task
    # options for each task event (three on Key-Door-Treasure), each seen from at most three
    # regions
    capacity: int | None = None
    alpha: float = 0.1  # SMDP Q-learning rate
    gamma: float = 0.9  # manager discount
    epsilon_init: float = 0.995  # epsilon at episode 0
    epsilon_decay: float = 0.95  # per-episode factor of epsilon
    epsilon_min: float = 0.005  # floor of epsilon
    option_max_steps: int = 6  # an option ends after this many steps ("steps per iteration")
    success_reward: float = 0.8  # worker reward for reaching the target region
    wrong_region_reward: float = -0.1  # worker reward for leaving into another region
    task_reward: float = 1.0  # worker reward for the task event a task option aims for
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
        _check(
            self.option_max_steps >= 1,
            "manager.option_max_steps",
            "must be >= 1",
            self.option_max_steps,
        )

    def option_capacity(self, num_regions: int, num_events: int = 3) -> int:
        """``capacity``, or the bound that ``capacity=None`` stands for."""
        return self.capacity if self.capacity is not None else 5 * num_regions + 3 * num_events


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
class AgentConfig:
    """What learns: the hierarchy, or a flat baseline on the same env and budget.

    "hrl" is this package's agent (its settings are the manager, worker, loss, replay and
    collector groups; it reads only ``kind`` here). "flat_ppo" is TorchRL's ``ClipPPOLoss``
    with GAE; "flat_sil" is TorchRL's ``A2CLoss`` plus :class:`~torchrl_hrl.objectives.SILLoss`
    over the prioritised buffer of ``replay`` filled with whole episodes' returns (the flat
    baseline of Steccanella et al.). A flat agent acts on a one-hot encoding of
    ``input_keys`` with an MLP actor and critic, collecting ``steps_per_batch`` steps of
    every grid per update with one process. The defaults are the PPO recipe of TorchRL's
    tutorials; :func:`agent_preset` (the recipe's ``agent=flat_sil``) has A2C's
    (docs/RESULTS.md has the tuning sweeps).
    """

    kind: str = "hrl"  # "hrl", "flat_ppo" or "flat_sil"
    # observations the flat agent sees, one-hot encoded and concatenated; empty: the env's
    # cell and stage (position, stage; on MiniGrid also direction), what the hierarchy sees
    input_keys: list[str] = field(default_factory=list)
    hidden_size: int = 64  # width of the actor's and the critic's hidden layers
    num_layers: int = 2  # hidden layers of each
    lr: float = 3e-4  # Adam learning rate
    gamma: float = 0.99  # discount
    gae_lambda: float = 0.95  # GAE lambda
    entropy_coeff: float = 0.01  # entropy bonus
    critic_coeff: float = 0.5  # value-loss weight
    max_grad_norm: float = 0.5  # gradient clipping per update (0 disables it)
    steps_per_batch: int = 128  # steps of every grid per update (frames: env.num_envs * this)
    epochs: int = 4  # flat_ppo: passes over each batch
    minibatches: int = 4  # flat_ppo: minibatches per pass
    clip_epsilon: float = 0.2  # flat_ppo: the ratio clip
    sil_updates: int = 4  # flat_sil: SIL updates per batch
    sil_value_coeff: float = 0.01  # flat_sil: SIL value-loss weight

    #: the fields each kind reads besides ``kind``
    FLAT_FIELDS = (
        "input_keys",
        "hidden_size",
        "num_layers",
        "lr",
        "gamma",
        "gae_lambda",
        "entropy_coeff",
        "critic_coeff",
        "max_grad_norm",
        "steps_per_batch",
    )
    PPO_FIELDS = ("epochs", "minibatches", "clip_epsilon")
    SIL_FIELDS = ("sil_updates", "sil_value_coeff")

    def read_fields(self) -> tuple[str, ...]:
        """The fields of this kind (the others must stay at their defaults)."""
        if self.kind == "hrl":
            return ()
        own = self.PPO_FIELDS if self.kind == "flat_ppo" else self.SIL_FIELDS
        return self.FLAT_FIELDS + own

    def __post_init__(self) -> None:
        _check_finite(self, "agent")
        _check(self.kind in AGENT_KINDS, "agent.kind", f"must be one of {AGENT_KINDS}", self.kind)
        read = self.read_fields()
        for item in fields(self):
            if item.name != "kind" and item.name not in read:
                value = getattr(self, item.name)
                default = item.default_factory() if callable(item.default_factory) else item.default
                _check(
                    value == default,
                    f"agent.{item.name}",
                    f"is not read with agent.kind={self.kind}; it must stay {default!r}",
                    value,
                )
        for name in ("hidden_size", "num_layers", "steps_per_batch", "epochs", "minibatches"):
            _check(getattr(self, name) >= 1, f"agent.{name}", "must be >= 1", getattr(self, name))
        _check(0 < self.lr <= 1, "agent.lr", "must be in (0, 1]", self.lr)
        for name in ("gamma", "gae_lambda"):
            value = getattr(self, name)
            _check(0.0 <= value <= 1.0, f"agent.{name}", "must be in [0, 1]", value)
        for name in ("entropy_coeff", "critic_coeff", "max_grad_norm", "sil_value_coeff"):
            value = getattr(self, name)
            _check(value >= 0, f"agent.{name}", "must be >= 0", value)
        _check(self.sil_updates >= 0, "agent.sil_updates", "must be >= 0", self.sil_updates)
        _check(
            0 < self.clip_epsilon < 1, "agent.clip_epsilon", "must be in (0, 1)", self.clip_epsilon
        )


def agent_preset(kind: str) -> AgentConfig:
    """The recipe's ``agent=<kind>`` option: A2C's short rollouts and learning rate for
    "flat_sil" (the SIL paper's A2C settings), the class defaults otherwise."""
    if kind == "flat_sil":
        return AgentConfig(kind=kind, lr=7e-4, steps_per_batch=5)
    return AgentConfig(kind=kind)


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
class TrainConfig:
    """A whole run."""

    env: EnvConfig = field(default_factory=EnvConfig)
    worker: WorkerConfig = field(default_factory=WorkerConfig)
    manager: ManagerConfig = field(default_factory=ManagerConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    replay: ReplayConfig = field(default_factory=ReplayConfig)
    collector: CollectorConfig = field(default_factory=CollectorConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    agent: AgentConfig = field(default_factory=AgentConfig)
    budget: BudgetConfig = field(default_factory=BudgetConfig)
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
        if self.agent.kind != "hrl":
            # the hierarchy's groups: a flat agent would ignore them, so a change is refused
            ignored = {"worker": WorkerConfig, "manager": ManagerConfig, "loss": LossConfig}
            if self.agent.kind == "flat_ppo":
                ignored["replay"] = ReplayConfig
            for name, group in ignored.items():
                _check_unchanged(getattr(self, name), group(), name, self.agent.kind)
            _check(
                self.collector.steps_per_batch == CollectorConfig().steps_per_batch,
                "collector.steps_per_batch",
                f"is the hierarchy's; with agent.kind={self.agent.kind} set agent.steps_per_batch",
                self.collector.steps_per_batch,
            )
            _check(
                self.collector.kind == "single",
                "collector.kind",
                f"must be 'single' with agent.kind={self.agent.kind} (a flat agent collects "
                "with one process)",
                self.collector.kind,
            )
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

    @classmethod
    def from_dict(cls, data: dict) -> TrainConfig:
        """Rebuild a config from ``dataclasses.asdict`` output (e.g. a checkpoint's copy)."""
        groups = {
            "env": EnvConfig,
            "worker": WorkerConfig,
            "manager": ManagerConfig,
            "loss": LossConfig,
            "replay": ReplayConfig,
            "collector": CollectorConfig,
            "logger": LoggerConfig,
            "agent": AgentConfig,
            "budget": BudgetConfig,
        }
        unknown = set(data) - {f for f in cls.__dataclass_fields__}
        if unknown:
            raise ValueError(f"unknown config keys {sorted(unknown)}")
        values = {k: groups[k](**v) if k in groups else v for k, v in data.items()}
        return cls(**values)


@dataclass
class TransferConfig:
    """What each task of a transfer run (:func:`~torchrl_hrl.experiment.transfer.run_transfer`)
    takes over from the learner of the task before it; the rest is built fresh, as a run of
    its own would be. The defaults are the protocol of Steccanella et al. 2020: everything
    but the manager. Options, networks, optimiser state and SIL transitions are all indexed by
    option id, so only ``keep_registry`` (the ids) makes them mean the same options."""

    # the option registry: ids, kinds and targets, every navigation and task option dormant
    # (never offered) until the new task observes it again (OptionRegistry.make_dormant)
    keep_registry: bool = True
    keep_networks: bool = True  # the workers' weights (every option's policy and value)
    keep_optimizer: bool = True  # the workers' Adam state
    keep_buffer: bool = True  # the SIL buffer: its transitions and their priorities
    # the manager's Q-table and its epsilon schedule (continued from the episodes of the tasks
    # before); false: a zero Q-table and epsilon from epsilon_init
    keep_manager: bool = False

    def __post_init__(self) -> None:
        if not self.keep_registry:
            for name in ("keep_networks", "keep_optimizer", "keep_buffer"):
                _check(
                    not getattr(self, name),
                    f"transfer.{name}",
                    "needs transfer.keep_registry=true (without the registry the option ids of "
                    "the task before name other options)",
                    getattr(self, name),
                )


def check_transfer(config: TrainConfig, tasks: int) -> None:
    """``ValueError`` (one line, naming the key) unless ``config`` can run ``tasks`` tasks of
    a transfer run: the hierarchy on Key-Door-Treasure or a MiniGrid env with tasks."""
    _check(tasks >= 2, "tasks", "must be >= 2 (a transfer run is a sequence of tasks)", tasks)
    _check(
        config.env.name in ("kdt", "minigrid"),
        "env.name",
        "must be 'kdt' or 'minigrid' for a transfer run (the envs with tasks of one world)",
        config.env.name,
    )
    _check(
        config.env.name != "minigrid" or config.env.id in MINIGRID_TASK_IDS,
        "env.id",
        f"has no tasks, so no transfer run (MiniGrid ids with tasks: "
        f"{', '.join(MINIGRID_TASK_IDS)})",
        config.env.id,
    )
    _check(
        config.agent.kind == "hrl",
        "agent.kind",
        "must be 'hrl' for a transfer run (a flat agent has no options to transfer)",
        config.agent.kind,
    )


@dataclass
class TransferRunConfig(TrainConfig):
    """The transfer recipe's config (``recipes/transfer.py``): a :class:`TrainConfig` for every
    task (``env.task`` is the first task; the i-th is ``env.task + i * task_stride``), the
    number of tasks and the :class:`TransferConfig` switches."""

    tasks: int = 3  # tasks of the world, trained one after the other from env.task on
    # the i-th task of the run is env.task + i * task_stride; 0 trains the first task again and
    # again, so a kept learner meets the task it learnt: the most transfer can save
    task_stride: int = 1
    transfer: TransferConfig = field(default_factory=TransferConfig)

    def __post_init__(self) -> None:
        super().__post_init__()
        check_transfer(self, self.tasks)
        _check(self.task_stride >= 0, "task_stride", "must be >= 0", self.task_stride)

    def train_config(self) -> TrainConfig:
        """The :class:`TrainConfig` part (every field but ``tasks``, ``task_stride`` and
        ``transfer``)."""
        return TrainConfig(**{item.name: getattr(self, item.name) for item in fields(TrainConfig)})
