"""Env families: one config dataclass per family, each owning what it builds, registered by name.

A family is the config of one kind of env (Key-Door-Treasure, a MiniGrid task, any gymnasium env,
or your own): a dataclass subclassing :class:`EnvConfig` that validates only its own fields and
builds its base env, its compression, its task transforms, and says its task shape, its most task
reward, its grid and its tasks. Nothing outside a family's module branches on its name: the rest
of the package calls these methods (Tianshou's ``highlevel/env.py`` ``EnvFactory`` idea, spelt as
Hydra structured configs).

Adding a family is one module plus one registration::

    @dataclass
    class CorridorEnvConfig(EnvConfig):
        name: str = "corridor"   # the family's name: its field default, stored in every config
        length: int = 6          # the family's own fields, each documented
        def make_base_env(self, *, num_envs, seed, device, stream=0): ...
        def make_compression(self, *, seed): ...
        def task_shape(self, *, seed, device="cpu"): ...

    register_env_family(CorridorEnvConfig, {"corridor": CorridorEnvConfig()})

The options (``{"corridor": ...}``) become Hydra's ``env=corridor``. The recipes find families
in the modules named by the environment variable :data:`FAMILY_MODULES_VARIABLE`
(``TORCHRL_HRL_ENV_FAMILIES=my_package.corridor,other.module``, comma-separated), imported before
the config groups are registered and before a saved config is rebuilt, so
``TORCHRL_HRL_ENV_FAMILIES=corridor python recipes/train.py env=corridor`` trains it and its
saved configs (checkpoints, ``summary.json``) load again (``tests/test_toy_env_family.py``). A
variable rather than a command-line override: the ``env=`` options must be registered before
Hydra composes the command line, and a launcher's job processes inherit the variable. An env
that does not observe the task events and ``elapsed_steps`` itself adds the transforms that make
them in :meth:`EnvConfig.task_transforms`
(:func:`~torchrl_hrl.envs.gym.stage_transforms` for a gymnasium-style ``stage``).
"""

from __future__ import annotations

import importlib
import math
import os
import re
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from typing import Any, ClassVar

import torch
from torchrl.envs import EnvBase, Transform

from torchrl_hrl.compression.base import StateCompression

#: The compressions fitted from a warm-up walk (torchrl_hrl.experiment.warmup) rather than drawn.
FITTED_COMPRESSIONS = ("kmeans", "graph")
#: The compressions of the grid families (Key-Door-Treasure, MiniGrid).
GRID_COMPRESSIONS = ("tiles", "connected", *FITTED_COMPRESSIONS)
REWARDS = ("progress", "native")
#: The environment variable naming the modules that register more families (comma-separated).
FAMILY_MODULES_VARIABLE = "TORCHRL_HRL_ENV_FAMILIES"
#: The modules of the package's own families, each registering itself on import.
BUILTIN_FAMILY_MODULES = (
    "torchrl_hrl.envs.kdt.config",
    "torchrl_hrl.envs.minigrid.config",
    "torchrl_hrl.envs.gym.config",
)


#: The distance between the stream seeds of two collector workers (:func:`stream_seed`).
STREAM_SEED_STRIDE = 1_000_003


def stream_seed(seed: int, stream: int) -> int:
    """The seed of random stream ``stream`` of a run seeded ``seed``: ``seed`` itself for stream
    0 (a one-process run), ``seed + STREAM_SEED_STRIDE * stream`` otherwise, so that the
    workers of one run and the runs of nearby seeds draw apart. The world (the layout) is
    always the run's seed's: a stream moves slips, starts and sampling only."""
    return seed + STREAM_SEED_STRIDE * stream


def check(condition: bool, key: str, message: str, value: object) -> None:
    """``ValueError`` ``"<key> <message>, got <value>"`` unless ``condition``."""
    if not condition:
        raise ValueError(f"{key} {message}, got {value!r}")


#: The largest float32, ``torch.finfo(torch.float32).max``: the rewards, rates and factors of a
#: config are used in float32 tensors, where a larger value is inf.
FLOAT32_MAX = 3.4028234663852886e38


def check_finite(group: object, prefix: str) -> None:
    """Every float field of a config group is a finite number, and one float32 holds (nan and
    inf pass range checks written as comparisons only half the time, so they are refused
    first; 1e39 is inf in the tensors it is used in)."""
    for item in fields(group):
        value = getattr(group, item.name)
        if isinstance(value, float):
            check(
                math.isfinite(value) and abs(value) <= FLOAT32_MAX,
                f"{prefix}.{item.name}",
                f"must be a finite number within float32's range (|value| <= {FLOAT32_MAX:.4g})",
                value,
            )


@dataclass(frozen=True)
class TaskShape:
    """What the learner's tables are sized by: the env's task stages and its action count."""

    num_stages: int  # stages; the task events are 1 .. num_stages (the last: the goal)
    num_actions: int


@dataclass
class EnvConfig:
    """The fields every env family has, and the methods the run calls on it.

    This base is the type of :class:`~torchrl_hrl.experiment.TrainConfig`'s ``env`` field (and
    the node Hydra merges the chosen ``env=`` option into); it builds nothing itself. A family
    subclasses it, sets ``name``'s default to its registered name and implements the methods
    that raise ``NotImplementedError`` here.
    """

    # the env family (the registered name of the config's class: "kdt", "minigrid", "gym", ...);
    # set by the env= option, fixed for a class; saved configs are rebuilt by it
    name: str = ""
    num_envs: int = 16  # grids (envs) stepped in parallel, all sharing one layout
    max_steps: int = 300  # episode truncation
    # the compression of the env's observation into (region, cell): each family says which it
    # takes (docs/ARCHITECTURE.md)
    compression: str = "connected"

    #: The discrete observation keys a flat agent sees by default (empty: it must name them).
    flat_input_keys: ClassVar[tuple[str, ...]] = ()

    def __post_init__(self) -> None:
        if type(self) is EnvConfig:  # the schema node: a family's option replaces it
            return
        check_finite(self, "env")
        family = type(self).family_name()
        check(
            self.name == family,
            "env.name",
            f"is {family!r} for {type(self).__name__} (another family is another env= option: "
            f"{', '.join(sorted(env_families()))})",
            self.name,
        )
        check(self.num_envs >= 1, "env.num_envs", "must be >= 1", self.num_envs)
        check(self.max_steps >= 1, "env.max_steps", "must be >= 1", self.max_steps)

    @classmethod
    def family_name(cls) -> str:
        """The family's registered name: its ``name`` field's default."""
        return cls.__dataclass_fields__["name"].default

    @property
    def fitted(self) -> bool:
        """The compression is fitted by a warm-up walk (kmeans, graph: grid families only)."""
        return False

    # ------------------------------------------------------------------------ what it builds
    def make_base_env(
        self, *, num_envs: int, seed: int, device: torch.device | str, stream: int = 0
    ) -> EnvBase:
        """The bare env: ``num_envs`` grids of the world of ``seed`` (its layout), on
        ``device``; ``stream > 0`` gives them the random stream :func:`stream_seed` ``(seed,
        stream)`` of their own where the family has one (the world stays the seed's)."""
        raise NotImplementedError(f"{type(self).__name__}.make_base_env")

    def make_compression(self, *, seed: int) -> StateCompression:
        """The compression of the run's observations (stateless)."""
        raise NotImplementedError(f"{type(self).__name__}.make_compression")

    def task_transforms(self, base: EnvBase) -> list[Transform]:
        """The transforms between the compression and the option machinery that give ``base``
        what the method reads (task events, ``elapsed_steps``, a progress reward); none by
        default: the env observes them itself."""
        return []

    def preflight(self, *, seed: int, device: torch.device | str) -> None:
        """Checks before anything is written (e.g. that a user's env exists and observes what
        the method reads); ``ValueError`` naming the key. Nothing by default."""

    # ------------------------------------------------------------------------ what it says
    def task_shape(self, *, seed: int, device: torch.device | str = "cpu") -> TaskShape:
        """The stages and actions of the env's task."""
        raise NotImplementedError(f"{type(self).__name__}.task_shape")

    def most_task_reward(self, *, seed: int, device: torch.device | str = "cpu") -> int:
        """The most task reward of an episode, as the episode log counts it (the final stage
        plus the goal): the task events. By default :meth:`task_shape`'s ``num_stages``."""
        return self.task_shape(seed=seed, device=device).num_stages

    def grid_size(self) -> tuple[int, int]:
        """``(width, height)`` of the env's grid (what a fitted compression tiles)."""
        raise ValueError(f"env.name={self.name}: its observation is not a grid of known size")

    def table_key(self) -> tuple[int, str]:
        """The sort key and name of the env in the recipes' tables and plots
        (``recipes/plot.py``, ``recipes/transfer_table.py``): ``(side, "16x16")`` for a grid
        whose size is the setting, after every such grid ``(sys.maxsize, id)`` for an env named
        by its id."""
        return sys.maxsize, self.name

    #: Whether ``recipes/evaluate.py`` can draw its frames (--gif, --png).
    renders: ClassVar[bool] = False

    def describe_size(self) -> str:
        """The setting to shrink when a run does not fit the machine (preflight's message)."""
        return f"env.name={self.name}"

    def task_envs(
        self, tasks: int, task_stride: int, env_ids: list[str], maps: Sequence[str] = ()
    ) -> list[EnvConfig]:
        """The env of each of the ``tasks`` tasks of a transfer run (``task_stride``,
        ``env_ids`` and ``maps``: :class:`~torchrl_hrl.experiment.config.TransferRunConfig`'s);
        a ``ValueError`` naming the key when the family cannot name its tasks."""
        raise ValueError(
            f"env.name={self.name} has no tasks, so no transfer run (families with tasks: "
            f"{', '.join(name for name, cls in sorted(env_families().items()) if cls.has_tasks)})"
        )

    #: Whether :meth:`task_envs` can name tasks (the families listed in transfer's refusals).
    has_tasks: ClassVar[bool] = False

    def task_label(self) -> Any:
        """What names this env's task in ``transfer.json`` (``env_tasks``)."""
        return None

    @classmethod
    def run_label(cls, choice: str, env: Mapping) -> str:
        """The env part of a run directory's name: the ``env=`` choice by default; ``env`` is
        the composed (unvalidated) env node."""
        return str(choice)


def id_label(choice: str, env_id: str) -> str:
    """``<choice>-<env id>`` (less a ``MiniGrid-`` prefix; ``/`` and ``:`` read ``_``): the run
    directory's env part of a family whose env has an id."""
    env_id = str(env_id).removeprefix("MiniGrid-")
    return f"{choice}-{re.sub(r'[^A-Za-z0-9._-]', '_', env_id)}"


@dataclass
class GridEnvConfig(EnvConfig):
    """The fields of the families on a grid of cells (Key-Door-Treasure, MiniGrid): its blocks,
    the fitted compressions, the layout and the task of the seed's world."""

    # side of a compression block; with "connected" on kdt it must divide size, otherwise a
    # ragged last row / column of blocks are regions of their own
    region_size: int = 4
    # "tiles": the thesis's k x k blocks; "connected": each block cut into its connected parts,
    # so a region never holds cells that cannot reach each other inside it; "kmeans" / "graph":
    # regions fitted on the cells and moves of a warm-up of random walks before the learner is
    # built (torchrl_hrl.compression.KMeansCompression, TransitionGraphCompression;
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
    layout: str = "per_run"  # "per_run" (drawn from the seed) or "per_episode"
    # task K of the seed's world (each family's docstring says what a task moves); null: the
    # seed's one layout as the env draws it
    task: int | None = None

    #: Whether a fitted compression's cell carries the agent's facing (MiniGrid's).
    with_direction: ClassVar[bool] = False
    has_tasks: ClassVar[bool] = True

    def __post_init__(self) -> None:
        super().__post_init__()
        check(self.region_size >= 1, "env.region_size", "must be >= 1", self.region_size)
        check(
            self.compression in GRID_COMPRESSIONS,
            "env.compression",
            f"must be one of {GRID_COMPRESSIONS}",
            self.compression,
        )
        check(
            self.layout in ("per_run", "per_episode"),
            "env.layout",
            "must be 'per_run' or 'per_episode'",
            self.layout,
        )
        self._check_fitted_compression()
        if self.task is not None:
            check(self.task >= 0, "env.task", "must be >= 0 or null", self.task)
            check(
                self.layout == "per_run",
                "env.layout",
                "must be 'per_run' with an env.task (a task is one layout of the seed's world)",
                self.layout,
            )

    def _check_fitted_compression(self) -> None:
        """The settings of env.compression=kmeans|graph, and only with them."""
        fitted = self.compression in FITTED_COMPRESSIONS
        if fitted:
            check(
                self.layout == "per_run",
                "env.layout",
                f"must be 'per_run' with env.compression={self.compression} (the regions are "
                "fitted on the run's one layout)",
                self.layout,
            )
        check(
            self.compression == "kmeans" or self.kmeans_k is None,
            "env.kmeans_k",
            "is read only with env.compression=kmeans; it must stay null",
            self.kmeans_k,
        )
        check(
            self.kmeans_k is None or self.kmeans_k >= 1,
            "env.kmeans_k",
            "must be >= 1 or null",
            self.kmeans_k,
        )
        check(self.region_cells >= 1, "env.region_cells", "must be >= 1", self.region_cells)
        check(self.warmup_steps >= 1, "env.warmup_steps", "must be >= 1", self.warmup_steps)
        check(
            fitted or not self.regions,
            "env.regions",
            f"is the fitted partition of env.compression={FITTED_COMPRESSIONS}; with "
            f"{self.compression!r} it must stay []",
            self.regions if len(self.regions) <= 8 else f"[{len(self.regions)} values]",
        )
        check(
            all(isinstance(r, int) and r >= -1 for r in self.regions),
            "env.regions",
            "must hold region ids >= 0 and -1 for walls",
            sorted(set(self.regions))[:8],
        )

    @property
    def fitted(self) -> bool:
        """The compression is fitted by a warm-up (kmeans, graph)."""
        return self.compression in FITTED_COMPRESSIONS

    def make_compression(self, *, seed: int) -> StateCompression:
        """The drawn compression (:meth:`drawn_compression`), or the saved partition
        ``env.regions`` of a kmeans / graph run."""
        if self.fitted:
            return self.fitted_compression()
        return self.drawn_compression(seed=seed)

    def drawn_compression(self, *, seed: int) -> StateCompression:
        """The "tiles" or "connected" compression of the family."""
        raise NotImplementedError(f"{type(self).__name__}.drawn_compression")

    def fitted_compression(self) -> StateCompression:
        """The saved partition ``env.regions`` of a kmeans / graph run, as its compression (the
        modules are imported here: scikit-learn and networkx cost a second to import)."""
        from torchrl_hrl.compression.graph import TransitionGraphCompression
        from torchrl_hrl.compression.kmeans import KMeansCompression

        if not self.regions:
            raise ValueError(
                f"env.compression={self.compression} needs its fitted partition in env.regions: "
                "HRLTrainer.from_config fits one in a warm-up (torchrl_hrl.experiment.warmup)"
            )
        width, height = self.grid_size()
        if len(self.regions) != width * height:
            raise ValueError(
                f"env.regions must hold one region per cell of the {width} x {height} grid "
                f"({width * height} values), got {len(self.regions)}"
            )
        table = torch.tensor(self.regions, dtype=torch.long).view(height, width)
        compression_class = {"kmeans": KMeansCompression, "graph": TransitionGraphCompression}
        return compression_class[self.compression](table, with_direction=self.with_direction)

    def layout_masks(self, base: EnvBase, *, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Bool ``[height, width]`` ``(passable, doors)`` of the run's layout (``base`` is the
        family's bare env): the cells that are not walls, and the door cells."""
        raise NotImplementedError(f"{type(self).__name__}.layout_masks")

    def task_envs(
        self, tasks: int, task_stride: int, env_ids: list[str], maps: Sequence[str] = ()
    ) -> list[EnvConfig]:
        """Tasks ``env.task + i * task_stride`` (``env.task`` null: from 0) of the seed's
        world."""
        check(
            not maps,
            "transfer.maps",
            f"names the map files of a transfer run of env.name=kdt; env.name={self.name} takes "
            "none, so it must stay []",
            list(maps),
        )
        check(
            not env_ids,
            "transfer.env_ids",
            f"names the gymnasium ids of a transfer run of env.name=gym; env.name={self.name}'s "
            "tasks are env.task + i * task_stride, so it must stay []",
            env_ids,
        )
        first = self.task or 0
        return [replace(self, task=first + i * task_stride) for i in range(tasks)]

    def task_label(self) -> Any:
        return self.task


# ------------------------------------------------------------------------------------ registry
_FAMILIES: dict[str, type[EnvConfig]] = {}
_OPTIONS: dict[str, EnvConfig] = {}
_loaded = False


def register_env_family(family: type[EnvConfig], options: Mapping[str, EnvConfig]) -> None:
    """Register ``family`` (a subclass of :class:`EnvConfig`) under its name, with ``options``,
    the Hydra options of ``env=`` (option name -> a config of the family). Idempotent for the
    same class; another class under a taken name or option is refused."""
    name = family.family_name()
    if not name:
        raise ValueError(f"{family.__name__}: its name field needs a default (the family name)")
    known = _FAMILIES.get(name)
    if known is not None and known.__qualname__ != family.__qualname__:
        raise ValueError(f"env family {name!r} is already registered by {known.__name__}")
    _FAMILIES[name] = family
    for option, config in options.items():
        if not isinstance(config, family):
            raise ValueError(f"env option {option!r} is not a {family.__name__}")
        other = _OPTIONS.get(option)
        if other is not None and other.name != name:
            raise ValueError(f"env option {option!r} is already family {other.name!r}'s")
        _OPTIONS[option] = config


def load_env_families() -> None:
    """Import the package's families and those of :data:`FAMILY_MODULES_VARIABLE` (once; a
    module named there later is imported at the next call)."""
    global _loaded
    if not _loaded:
        for module in BUILTIN_FAMILY_MODULES:
            importlib.import_module(module)
        _loaded = True
    for module in filter(None, os.environ.get(FAMILY_MODULES_VARIABLE, "").split(",")):
        try:
            importlib.import_module(module.strip())
        except ImportError as error:
            raise ValueError(
                f"{FAMILY_MODULES_VARIABLE}={module}: cannot import it ({error})"
            ) from None


def env_families() -> dict[str, type[EnvConfig]]:
    """Every registered family by name."""
    load_env_families()
    return dict(_FAMILIES)


def env_options() -> dict[str, EnvConfig]:
    """Every registered ``env=`` option (option name -> config)."""
    load_env_families()
    return dict(_OPTIONS)


def env_family(name: str) -> type[EnvConfig]:
    """The config class of the family ``name``; ``ValueError`` naming the registered ones."""
    families = env_families()
    if name not in families:
        raise ValueError(
            f"env.name={name!r} is not a registered env family ({', '.join(sorted(families))}; "
            f"name the module registering it in {FAMILY_MODULES_VARIABLE})"
        )
    return families[name]


#: The fields of the one ``EnvConfig`` of every family before the split (saved configs up to
#: issue 24 hold them all, the other families' at their defaults, which the new classes drop).
LEGACY_FIELDS = frozenset(
    (
        "name id size region_size compression kmeans_k region_cells warmup_steps regions "
        "num_envs slip max_steps interaction layout fixed_start bump_penalty reward task "
        "keep_door actions"
    ).split()
)


def env_config_from_dict(data: Mapping[str, Any]) -> EnvConfig:
    """The family config of a saved ``env`` dict (``dataclasses.asdict`` output; ``name``
    picks the family, "kdt" when missing). A dict saved before the families were split holds
    every family's fields: those its family does not have are dropped (they were at their
    defaults, or ignored by that family); any other unknown key is refused."""
    data = dict(data)
    family = env_family(data.get("name", "kdt"))
    data.setdefault("name", family.family_name())
    own = {item.name for item in fields(family)}
    unknown = sorted(set(data) - own - LEGACY_FIELDS)
    if unknown:
        raise ValueError(f"env: unknown config keys {unknown} for env.name={family.family_name()}")
    return family(**{key: value for key, value in data.items() if key in own})
