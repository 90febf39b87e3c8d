"""What a resumed run may change: every config field is classed, and a change is applied and
recorded or refused, never mixed in silently.

* ``IDENTITY``: what the run *is* (its task, its seed, its networks' shapes). A different value
  is another experiment: start a new run.
* ``CONTINUABLE``: applied from the resume point on (learning rates, loss weights, schedules,
  batch sizes, budgets) and recorded in ``summary.json`` as a change at episode N.
* ``REFUSED``: settings the saved state was built for (buffer sizes, the collector's processes,
  the logger's files, the device), which a continuing run cannot take.
"""

from __future__ import annotations

import enum
from dataclasses import asdict, fields, is_dataclass
from typing import Any

from torchrl_hrl.envs.family import EnvConfig, env_families
from torchrl_hrl.experiment.agents import AgentConfig, agent_kinds
from torchrl_hrl.experiment.config import TrainConfig


class ResumeRule(enum.Enum):
    IDENTITY = "identity"
    CONTINUABLE = "continuable"
    REFUSED = "refused"


#: Each config field (dotted) or whole group, and its rule; a field's own entry wins.
RESUME_RULES: dict[str, ResumeRule] = {
    "env": ResumeRule.IDENTITY,
    "worker": ResumeRule.IDENTITY,
    "seed": ResumeRule.IDENTITY,
    "manager.capacity": ResumeRule.REFUSED,  # the tables' shapes
    "manager.alpha": ResumeRule.CONTINUABLE,
    "manager.gamma": ResumeRule.CONTINUABLE,
    "manager.epsilon_init": ResumeRule.CONTINUABLE,
    "manager.epsilon_decay": ResumeRule.CONTINUABLE,
    "manager.epsilon_min": ResumeRule.CONTINUABLE,
    # how the manager explores: its counts and clocks are kept in either case
    "manager.exploration": ResumeRule.CONTINUABLE,
    "manager.epsilon_schedule": ResumeRule.CONTINUABLE,
    "manager.count_lambda": ResumeRule.CONTINUABLE,
    # the options' definition: what the workers were trained to do
    "manager.option_max_steps": ResumeRule.IDENTITY,
    "manager.success_reward": ResumeRule.IDENTITY,
    "manager.wrong_region_reward": ResumeRule.IDENTITY,
    "manager.task_success_reward": ResumeRule.IDENTITY,
    "manager.reference_update": ResumeRule.IDENTITY,
    "manager.credit_exploration": ResumeRule.IDENTITY,
    "loss": ResumeRule.CONTINUABLE,
    "replay.capacity": ResumeRule.REFUSED,  # the storage's size
    "replay.alpha": ResumeRule.REFUSED,  # the stored priorities carry the old exponent
    "replay.batch_size": ResumeRule.CONTINUABLE,
    "replay.beta": ResumeRule.CONTINUABLE,
    "collector.kind": ResumeRule.REFUSED,  # the saved acting state is one collector's
    "collector.workers": ResumeRule.REFUSED,
    "collector.steps_per_batch": ResumeRule.CONTINUABLE,
    "collector.steps_per_discovery": ResumeRule.CONTINUABLE,
    "logger.backend": ResumeRule.REFUSED,  # the logged scalars live in the old backend's files
    "logger.project": ResumeRule.REFUSED,
    "logger.progress": ResumeRule.CONTINUABLE,
    "agent": ResumeRule.CONTINUABLE,  # a flat agent's learning settings
    "agent.kind": ResumeRule.IDENTITY,
    "agent.input_keys": ResumeRule.IDENTITY,  # the networks' inputs and shapes
    "agent.hidden_size": ResumeRule.IDENTITY,
    "agent.num_layers": ResumeRule.IDENTITY,
    "budget.env_steps": ResumeRule.CONTINUABLE,  # and only upwards
    "episodes": ResumeRule.CONTINUABLE,  # and only upwards
    "checkpoint_every": ResumeRule.CONTINUABLE,
    "resume": ResumeRule.CONTINUABLE,  # the command, not the run
    "overwrite": ResumeRule.CONTINUABLE,
    "preflight": ResumeRule.CONTINUABLE,  # the check before the run, not the run
    "device": ResumeRule.REFUSED,  # random streams differ between devices
}
#: Fields that say how the command runs, not what the run computes: never recorded as changes.
COMMAND_FIELDS = ("resume", "overwrite", "logger.progress", "preflight.first_episode_s")


class ResumeRefusedError(ValueError):
    """A resume asks for a change its rule refuses."""


def field_names(config: type | object = TrainConfig, prefix: str = "") -> list[str]:
    """Every leaf field of a config dataclass, dotted: for its env and agent those of every
    registered env family and agent kind (of a config instance: of its own classes)."""
    names = []
    for item in fields(config):
        name = f"{prefix}{item.name}"
        if not isinstance(config, type):
            value = getattr(config, item.name)
            names += field_names(value, f"{name}.") if is_dataclass(value) else [name]
            continue
        value = item.default_factory() if callable(item.default_factory) else item.default
        if isinstance(value, EnvConfig | AgentConfig):
            classes = env_families() if isinstance(value, EnvConfig) else agent_kinds()
            leaves = [field_names(cls, f"{name}.") for cls in classes.values()]
            names += list(dict.fromkeys(leaf for group in leaves for leaf in group))
        elif is_dataclass(value):
            names += field_names(type(value), f"{name}.")
        else:
            names.append(name)
    return names


def _leaf_names(config: dict[str, Any], prefix: str = "") -> list[str]:
    """Every leaf of a config as nested dicts, dotted."""
    names = []
    for key, value in config.items():
        if isinstance(value, dict):
            names += _leaf_names(value, f"{prefix}{key}.")
        else:
            names.append(f"{prefix}{key}")
    return names


def rule_of(name: str) -> ResumeRule:
    """The rule of a dotted field: its own entry, else its group's."""
    if name in RESUME_RULES:
        return RESUME_RULES[name]
    return RESUME_RULES[name.split(".")[0]]


#: Budgets, which a resumed run may only raise (None: no such budget, above any number).
BUDGET_FIELDS = ("episodes", "budget.env_steps")


def _leaf(config: dict[str, Any], name: str, *, default: bool = True) -> Any:
    """The value of a dotted field; a field the saved config predates has its default (the
    value that run ran with), one that no default has (another family's) ``None``."""
    node: Any = config
    for part in name.split("."):
        if not isinstance(node, dict) or part not in node:
            return _leaf(asdict(TrainConfig()), name, default=False) if default else None
        node = node[part]
    return node


def _lowered(old: int | None, new: int | None) -> bool:
    return new is not None and (old is None or new < old)


def resume_changes(saved: dict[str, Any], new: dict[str, Any], *, episode: int) -> list[dict]:
    """The continuable changes from a checkpoint's config ``saved`` to ``new`` (both as nested
    dicts, ``saved`` as this version's classes hold it: ``asdict(TrainConfig.from_dict(...))``),
    as ``{"episode", "key", "old", "new"}`` records; raises :class:`ResumeRefusedError` (one
    line) at the first change its rule refuses. The fields compared are those of ``new``'s env
    family and agent kind, then any other of ``saved``'s (an env family or agent kind changed:
    refused by ``env.name`` / ``agent.kind`` first)."""
    changes = []
    names = list(dict.fromkeys(_leaf_names(new) + _leaf_names(saved)))
    for name in names:
        old, value = _leaf(saved, name), _leaf(new, name)
        if old == value or name in COMMAND_FIELDS:
            continue
        rule = rule_of(name)
        if rule is ResumeRule.IDENTITY:
            raise ResumeRefusedError(
                f"resume cannot change {name} ({old!r} -> {value!r}): it is part of what the "
                "run is; start a new run instead"
            )
        if rule is ResumeRule.REFUSED:
            raise ResumeRefusedError(
                f"resume cannot change {name} ({old!r} -> {value!r}): the saved state was built "
                "for the old value"
            )
        if name in BUDGET_FIELDS and _lowered(old, value):
            raise ResumeRefusedError(
                f"resume cannot lower {name} ({old} -> {value}): a budget may only grow"
            )
        changes.append({"episode": episode, "key": name, "old": old, "new": value})
    return changes
