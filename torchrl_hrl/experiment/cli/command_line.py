"""The train recipe's command line checked before Hydra starts a job: one line per mistake.

Hydra reports a misspelt key or a badly typed value as a multi-line message with exit code 1,
after it has created the run directory; an unknown ``+key`` it adds without complaint, and the
structured config then drops it. :func:`check_command_line` composes the config of every job
the command line asks for (each combination of a ``-m`` sweep) and returns the first mistake as
one line, so the recipe can exit 2 before Hydra writes anything. Two jobs of a sweep with the
same config (``seed=0,0``) would get the same run directory: that is a mistake too.
"""

from __future__ import annotations

import itertools
import os
from dataclasses import asdict, fields, is_dataclass
from pathlib import Path

from hydra import compose, initialize_config_dir
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.errors import HydraException, OverrideParseException
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from torchrl_hrl.envs.family import EnvConfig, env_families, env_family
from torchrl_hrl.experiment import TrainConfig
from torchrl_hrl.experiment.agents import AgentConfig, agent_kind, agent_kinds
from torchrl_hrl.experiment.cli.config_store import register_configs
from torchrl_hrl.experiment.config import TrainRunConfig
from torchrl_hrl.experiment.preflight import check_machine
from torchrl_hrl.experiment.run_directory import config_digest

CONFIG_DIR = Path(__file__).resolve().parent / "config"
MULTIRUN_FLAGS = ("-m", "--multirun")
#: Most jobs of a sweep composed up front (each takes a few milliseconds).
MAX_CHECKED_JOBS = 4096
#: The configs (by digest) whose machine check :func:`check_command_line` passed in this
#: process: the recipe does not check them again (:func:`check_machine_once`). A job that a
#: launcher starts in another process or on another machine is checked there.
_MACHINE_CHECKED: set[str] = set()


def check_machine_once(config: TrainConfig) -> None:
    """:func:`~torchrl_hrl.experiment.preflight.check_machine`, unless this process already
    ran it on ``config`` (the command line's check of the same job)."""
    digest = config_digest(asdict(config))
    if digest not in _MACHINE_CHECKED:
        check_machine(config)
        _MACHINE_CHECKED.add(digest)


def _schema_of(default: object, value: object) -> type:
    """The dataclass a composed group is checked against: the default's, or for the env and the
    agent the class its family or kind names (``env.name``, ``agent.kind``)."""
    if isinstance(value, dict):
        if isinstance(default, EnvConfig) and "name" in value:
            return env_family(value["name"])
        if isinstance(default, AgentConfig) and "kind" in value:
            return agent_kind(value["kind"])
    return type(default)


def _field_names(node: object) -> list[str]:
    """The fields of a config group; for the env and the agent those of every registered family
    or kind (an override is checked before the family is known)."""
    if isinstance(node, EnvConfig):
        classes = list(env_families().values())
    elif isinstance(node, AgentConfig):
        classes = list(agent_kinds().values())
    else:
        classes = [type(node)]
    return list(dict.fromkeys(item.name for cls in classes for item in fields(cls)))


def _unknown_keys(node: dict, schema: type, prefix: str = "") -> list[str]:
    """Keys of a composed config that the structured config has no field for."""
    names = {item.name: item for item in fields(schema)}
    unknown = []
    for key, value in node.items():
        if key not in names:
            unknown.append(f"{prefix}{key}")
            continue
        item = names[key]
        default = item.default_factory() if callable(item.default_factory) else item.default
        if is_dataclass(default) and isinstance(value, dict):
            unknown += _unknown_keys(value, _schema_of(default, value), f"{prefix}{key}.")
    return unknown


def _not_a_key(key: str, root: type = TrainRunConfig) -> str:
    """The message for a dotted key the config does not have, with the keys its group has."""
    node: object = root()
    for part in key.split(".")[:-1]:
        value = getattr(node, part, None)
        if not is_dataclass(value):
            break
        node = value
    allowed = ", ".join(_field_names(node))
    return f"{key} is not a config key (allowed: {allowed})"


def _check_key(key: str, root: type = TrainRunConfig) -> None:
    """``ValueError`` unless ``key`` (dotted, a group or a field) is in the config (an env or
    agent field: in some family or kind; the composed config is checked against the chosen
    one)."""
    node: object = root()
    for part in key.split("."):
        if not is_dataclass(node) or part not in _field_names(node):
            raise ValueError(_not_a_key(key, root))
        node = getattr(node, part, None)


def validated_config(cfg: DictConfig, root: type = TrainRunConfig) -> TrainConfig:
    """The composed config as the train recipe's :class:`TrainRunConfig` (or the ``root``
    schema, e.g. the transfer recipe's); ``ValueError`` (one line, naming the key) for a bad
    value or a key the config does not have."""
    container = OmegaConf.to_container(cfg, resolve=True)
    container.pop("hydra", None)
    unknown = _unknown_keys(container, root)
    if unknown:
        raise ValueError(_not_a_key(unknown[0], root))
    try:
        return OmegaConf.to_object(cfg)
    except OmegaConfBaseException as error:
        raise ValueError(_first_line(error)) from None


def _first_line(error: BaseException) -> str:
    """A Hydra / OmegaConf error as one line: its message's first line, the options Hydra lists
    for an unknown group choice, and its cause's first line."""
    text = str(error).strip()
    lines = [text.splitlines()[0] if text else type(error).__name__]
    if "Available options in" in text:
        listed = text.split("Available options in", 1)[1].split("Config search path")[0]
        group, _, options = listed.partition(":")
        lines.append(f"(allowed for {group.strip()}: {', '.join(options.split())})")
    cause = error.__cause__
    if cause is not None and str(cause).strip():
        cause_line = str(cause).strip().splitlines()[0]
        if cause_line not in lines[0]:
            lines.append(cause_line)
    return " ".join(lines)


def _jobs(overrides: list[str], multirun: bool, root: type = TrainRunConfig) -> list[list[str]]:
    """The override lists of every job: one, or the product of a sweep's values."""
    parsed = OverridesParser.create().parse_overrides(overrides)
    choices = []
    for override in parsed:
        if override.is_hydra_override():
            continue  # hydra.* settings: Hydra's own checks
        _check_key(override.key_or_group.lstrip("+~"), root)
        if override.is_delete():  # the run directory's name and the schema need every key
            raise ValueError(
                f"{override.input_line}: a config key cannot be deleted; set it instead "
                f"({override.key_or_group.lstrip('~')}=<value>)"
            )
        if override.is_sweep_override():
            if not multirun:
                raise ValueError(
                    f"{override.input_line}: a sweep over several values needs -m (--multirun)"
                )
            key = override.get_key_element()
            choices.append([f"{key}={value}" for value in override.sweep_string_iterator()])
        else:
            choices.append([override.input_line])
    return [list(job) for job in itertools.islice(itertools.product(*choices), MAX_CHECKED_JOBS)]


def _unparsable(overrides: list[str], error: OverrideParseException) -> str:
    """The override Hydra's grammar cannot read, as one line. A path or a non-ASCII value it
    reads only quoted (``/tmp/é``, a path with ``#``, ``!``, ``~`` or a parenthesis) is given
    in its quoted form."""
    parser = OverridesParser.create()
    for override in overrides:
        try:
            parser.parse_overrides([override])
        except OverrideParseException:
            key, equals, value = override.partition("=")
            quoted = f"{key}='{value}'"
            # a path or a name, not a number Hydra could not read (seed=2^64 stays unquoted)
            if not equals or "'" in value or (value.isascii() and "/" not in value):
                break
            try:
                parser.parse_overrides([quoted])
            except OverrideParseException:
                break
            return (
                f"config error: cannot parse the override {override}: Hydra reads this value "
                f'only quoted; pass "{quoted}" (the single quotes must reach Hydra, so quote '
                "them for the shell)"
            )
    line = str(error).strip().splitlines()[0]
    return f"config error: cannot parse the override ({line}); overrides are key=value"


def _unread_override(job: list[str], config: TrainConfig) -> str | None:
    """An override of ``job`` that its ``config`` does not read (``collector.workers`` with
    ``collector.kind=single``, ``seed`` with ``seeds``), as one line: Hydra takes it and the
    run ignores it. Not
    checked on a resume, which repeats its run's command line (the resume policy compares it
    with the saved config and refuses a change of these keys)."""
    if config.resume is not None:
        return None
    unread = config.collector.unread_fields()
    for override in OverridesParser.create().parse_overrides(job):
        group, _, name = override.key_or_group.lstrip("+~").partition(".")
        if group == "seed" and getattr(config, "seeds", None) is not None:
            return (
                f"{override.input_line}: seed is not read by a seed group (its runs' seeds "
                "are seeds=), so leave it out"
            )
        if group == "collector" and name in unread:
            return (
                f"{override.input_line}: collector.{name} is read only by {unread[name]}; this "
                f"run has collector.kind={config.collector.kind}, so leave it out"
            )
    return None


def check_command_line(
    argv: list[str], *, config_name: str = "train", root: type = TrainRunConfig
) -> str | None:
    """The first mistake of the train recipe's arguments as one line, or ``None``; another
    recipe's with its ``config_name`` and ``root`` schema (``transfer``, ``TransferRunConfig``).

    Arguments other than overrides and ``-m`` (``--help``, ``--cfg``, ...) are Hydra's: then
    nothing is checked here.
    """
    if any(arg.startswith("-") and arg not in MULTIRUN_FLAGS for arg in argv):
        return None
    register_configs()
    multirun = any(arg in MULTIRUN_FLAGS for arg in argv)
    overrides = [arg for arg in argv if arg not in MULTIRUN_FLAGS]
    try:
        jobs = _jobs(overrides, multirun, root)
    except OverrideParseException as error:
        return _unparsable(overrides, error)
    except ValueError as error:
        return f"config error: {error}"
    directories: dict[str, int] = {}  # a job's run directory (its digest, or resume) -> job
    try:
        with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
            for number, job in enumerate(jobs):
                composed = compose(config_name=config_name, overrides=job)
                config = validated_config(composed, root)
                unread = _unread_override(job, config)
                if unread is not None:
                    return f"config error: {unread}"
                check_machine_once(config)
                directory = getattr(config, "resume", None) or config_digest(
                    OmegaConf.to_container(composed, resolve=True)
                )
                if directory in directories:
                    first = directories[directory]
                    return (
                        f"config error: jobs #{first} ({' '.join(jobs[first])}) and #{number} "
                        f"({' '.join(job)}) would write the same run directory: two jobs of a "
                        "sweep must differ in a value that is not resume, overwrite, "
                        "logger.progress or preflight.*"
                    )
                directories[directory] = number
    except (HydraException, OmegaConfBaseException) as error:
        return f"config error: {_first_line(error)}"
    except ValueError as error:
        return f"config error: {error}"
    return None


def unwritable_directory(argv: list[str]) -> str | None:
    """One line when the file system cannot take the directory Hydra makes for the command
    (``hydra.run.dir``, or ``hydra.sweep.dir`` with ``-m``; the part before any ``${``):
    Hydra makes it before the recipe runs and reports a failure as a traceback. Checked on
    the nearest directory that exists (a read-only file system, no permission); not with
    Hydra's own arguments (``--help``, ``--cfg``, ...), which write nothing."""
    if any(arg.startswith("-") and arg not in MULTIRUN_FLAGS for arg in argv):
        return None
    multirun = any(arg in MULTIRUN_FLAGS for arg in argv)
    key, default = ("hydra.sweep.dir", "multirun") if multirun else ("hydra.run.dir", "runs")
    value = next((arg.split("=", 1)[1] for arg in argv if arg.startswith(f"{key}=")), default)
    path = Path(value.split("${", 1)[0] or ".").absolute()
    existing = next(parent for parent in (path, *path.parents) if parent.exists())
    if existing.is_dir() and os.access(existing, os.W_OK | os.X_OK):
        return None
    return f"file system error: {key}={value}: {existing} cannot be written"
