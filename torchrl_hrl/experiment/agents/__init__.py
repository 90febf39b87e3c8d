"""Agent kinds: one config dataclass per kind of learner, each building its own, registered by
name as the Hydra options of ``agent=`` (``hrl``, ``flat_ppo``, ``flat_sil``).

:class:`AgentConfig` is the type of :class:`~torchrl_hrl.experiment.TrainConfig`'s ``agent``
field and lists what the run asks of an agent: its cross-group checks, its learner, how many
steps a collected part has, its preflight, the settings a resumed run applies, and whether it
transfers. Nothing outside a kind's module branches on its name. A new kind is one module with
a subclass plus one :func:`register_agent` call, imported before the config groups are
registered.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any, ClassVar, NamedTuple

from torchrl_hrl.envs.family import check, check_finite

if TYPE_CHECKING:
    from tensordict.nn import TensorDictModuleBase
    from torchrl.data import Composite

    from torchrl_hrl.compression.base import StateCompression
    from torchrl_hrl.experiment.config import TrainConfig

#: The modules of the package's own kinds, each registering itself on import.
BUILTIN_AGENT_MODULES = ("torchrl_hrl.experiment.agents.hrl", "torchrl_hrl.experiment.agents.flat")


class Learner(NamedTuple):
    """What an agent kind builds for the trainer."""

    updater: Any  # the trainer's Updater (HRLUpdater, PPOUpdater, FlatSILUpdater)
    policy: TensorDictModuleBase  # what the collector runs
    # steps of a learning batch, a multiple of a collected part's; None: each part as it is
    steps_per_batch: int | None


@dataclass
class AgentConfig:
    """The fields every agent kind has (only its name), and what the run asks of it."""

    # the agent kind (the registered name of the config's class: "hrl", "flat_ppo",
    # "flat_sil"); set by the agent= option, fixed for a class; saved configs are rebuilt by it
    kind: str = ""

    #: Whether the env stack carries the compression and the option machinery (and the hierarchy's
    #: groups, worker / manager / loss, are read).
    uses_options: ClassVar[bool] = False

    def __post_init__(self) -> None:
        if type(self) is AgentConfig:  # the schema node: an agent= option replaces it
            return
        check_finite(self, "agent")
        kind = type(self).kind_name()
        check(
            self.kind == kind,
            "agent.kind",
            f"is {kind!r} for {type(self).__name__} (another kind is another agent= option: "
            f"{', '.join(sorted(agent_kinds()))})",
            self.kind,
        )

    @classmethod
    def kind_name(cls) -> str:
        """The kind's registered name: its ``kind`` field's default."""
        return cls.__dataclass_fields__["kind"].default

    def check_run(self, config: TrainConfig) -> None:
        """``ValueError`` (naming the key) for a setting of another group that this kind does
        not read or cannot run with; called by ``TrainConfig.__post_init__``."""

    def build(
        self,
        config: TrainConfig,
        compression: StateCompression | None = None,
        spec: Composite | None = None,
    ) -> Learner:
        """The learner of the run and the policy the collector runs; ``compression`` and
        ``spec`` (the observation spec of the run's env stack): the run's, built once (``None``:
        the kind builds what it needs)."""
        raise NotImplementedError(f"{type(self).__name__}.build")

    def collected_steps(self, config: TrainConfig) -> int:
        """Steps of every grid in a collected part."""
        raise NotImplementedError(f"{type(self).__name__}.collected_steps")

    def preflight(self, config: TrainConfig) -> None:
        """What :func:`~torchrl_hrl.experiment.preflight.check_machine` checks of this kind
        (``ValueError`` naming the key)."""

    def resumed_settings(self, config: TrainConfig) -> dict[str, Any]:
        """The continuable optimiser and buffer settings a resumed run applies over the loaded
        ones (the keyword arguments of the updater's ``apply_settings``)."""
        return {}

    def check_transfer(self) -> None:
        """``ValueError`` unless this kind can run a transfer run."""
        raise ValueError(
            f"agent.kind must be one that transfers for a transfer run (an agent without options "
            f"has none to transfer), got {self.kind!r}"
        )

    @classmethod
    def run_label(cls, choice: str, worker: str) -> str:
        """The agent part of a run directory's name (``worker``: the worker= choice)."""
        return str(choice)


# ------------------------------------------------------------------------------------ registry
_KINDS: dict[str, type[AgentConfig]] = {}
_OPTIONS: dict[str, AgentConfig] = {}
_loaded = False


def register_agent(kind: type[AgentConfig], options: Mapping[str, AgentConfig]) -> None:
    """Register ``kind`` (a subclass of :class:`AgentConfig`) under its name with ``options``,
    the Hydra options of ``agent=`` (option name -> a config of the kind)."""
    name = kind.kind_name()
    known = _KINDS.get(name)
    if known is not None and known.__qualname__ != kind.__qualname__:
        raise ValueError(f"agent kind {name!r} is already registered by {known.__name__}")
    _KINDS[name] = kind
    for option, config in options.items():
        if not isinstance(config, kind):
            raise ValueError(f"agent option {option!r} is not a {kind.__name__}")
        _OPTIONS[option] = config


def _load() -> None:
    global _loaded
    if not _loaded:
        for module in BUILTIN_AGENT_MODULES:
            importlib.import_module(module)
        _loaded = True


def agent_kinds() -> dict[str, type[AgentConfig]]:
    """Every registered kind by name."""
    _load()
    return dict(_KINDS)


def agent_options() -> dict[str, AgentConfig]:
    """Every registered ``agent=`` option (option name -> config)."""
    _load()
    return dict(_OPTIONS)


def agent_kind(name: str) -> type[AgentConfig]:
    """The config class of the kind ``name``; ``ValueError`` naming the registered ones."""
    kinds = agent_kinds()
    if name not in kinds:
        raise ValueError(f"agent.kind must be one of {tuple(sorted(kinds))}, got {name!r}")
    return kinds[name]


#: The fields of the one ``AgentConfig`` of every kind before the split (saved configs up to
#: issue 24 hold them all, the other kinds' at their defaults, which the new classes drop).
LEGACY_FIELDS = frozenset(
    (
        "kind input_keys hidden_size num_layers lr gamma gae_lambda entropy_coeff critic_coeff "
        "max_grad_norm steps_per_batch epochs minibatches clip_epsilon sil_updates "
        "sil_value_coeff"
    ).split()
)


def agent_config_from_dict(data: Mapping[str, Any]) -> AgentConfig:
    """The kind's config of a saved ``agent`` dict (``kind`` picks the class, "hrl" when
    missing); the fields of the one class before the split that this kind lacks are dropped,
    any other unknown key is refused."""
    data = dict(data)
    kind = agent_kind(data.get("kind", "hrl"))
    data.setdefault("kind", kind.kind_name())
    own = {item.name for item in fields(kind)}
    unknown = sorted(set(data) - own - LEGACY_FIELDS)
    if unknown:
        raise ValueError(f"agent: unknown config keys {unknown} for agent.kind={kind.kind_name()}")
    return kind(**{key: value for key, value in data.items() if key in own})
