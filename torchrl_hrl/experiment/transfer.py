"""Transfer between tasks of one world: each task starts from the learner of the task before.

The protocol of Steccanella et al. 2020 on Key-Door-Treasure: tasks ``0, 1, 2, ...`` of one
seed share the world (the wall column; with ``env.keep_door`` the door too) and move key, door
and treasure (:class:`~torchrl_hrl.envs.kdt.KeyDoorTreasureEnv`, "Tasks"); on MiniGrid's FourRooms
they share the walls, their openings and the start, and move the goal
(:func:`~torchrl_hrl.envs.minigrid.env.task_goal`); on gymnasium the tasks are the ids of
``transfer.env_ids``, which share the observation the compression reads; on Key-Door-Treasure
maps the files of ``transfer.maps``, which share the walls. Any env family that can
name its tasks transfers (:meth:`~torchrl_hrl.envs.family.EnvConfig.task_envs`). From one task
to the next the option registry, the workers' networks, their optimiser and the SIL buffer are
kept, the manager's Q-table and epsilon schedule start afresh, and each task gets the whole
budget of the config (``episodes``, ``budget.env_steps``). A kept registry's task options (and,
with ``transfer.keep_navigation=false``, its navigation options) are dormant in the new task
(:meth:`~torchrl_hrl.options.OptionRegistry.make_dormant`) until it observes them again: such an
option of the old task whose transition the new one never shows is never offered.
:class:`~torchrl_hrl.experiment.config.TransferConfig` switches each part.

Beside the transfer sequence the same tasks are trained from scratch (a fresh learner per task),
the baseline a transfer is judged against. The first task has nothing to take over: its one run
is the first of both sequences. The i-th task of a run is ``env.task + i * task_stride``; a
stride of 0 repeats the first task, so the kept learner meets the very task it learnt and only
what the switches reset is learnt again: the ceiling of what transfer can save. A transfer
directory holds, by position ``i`` in the sequence::

    task0/                the first task (episodes.csv, summary.json, checkpoint.pt, logs/)
    task1/transfer/       the second task from the first one's learner
    task1/scratch/        the second task from a fresh learner
    ...
    transfer_run.json     what the run was started with (tasks, task_stride, switches, config)
    transfer.json         per position: the figures of its transfer and scratch runs
                          (TASK_FIGURES), under "env_tasks" the env.task of each position,
                          under "most_task_reward" the most task reward of an episode

A stopped transfer run continues with ``config.resume`` set to its directory: a run with a
checkpoint continues from it (a finished one ends at once, giving back its learner), the
others start as they would have, and nothing of transfer_run.json may have changed.

Every run of a transfer directory uses one option capacity, sized for all its tasks (see
:func:`transfer_capacity`), so a task's transfer and scratch runs have the same networks.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from pathlib import Path

import torch

from torchrl_hrl.experiment.build import make_compression, most_task_reward, task_shape
from torchrl_hrl.experiment.checkpoint import CHECKPOINT_NAME
from torchrl_hrl.experiment.config import TrainConfig, TransferConfig, check_transfer
from torchrl_hrl.experiment.episodes import EpisodeLog
from torchrl_hrl.experiment.nested_runs import (
    NestedLayout,
    first_difference,
    open_nested_directory,
    remove_nested_run,
    write_json,
)
from torchrl_hrl.experiment.run_directory import (
    RunDirectoryError,
    RunLock,
)
from torchrl_hrl.experiment.summary import (
    REWARD_FRACTION,
    WINDOW,
    first_trailing_episode,
    first_trailing_mean,
)
from torchrl_hrl.experiment.trainer import HRLTrainer
from torchrl_hrl.learner import HRLUpdater
from torchrl_hrl.options.registry import NAVIGATION, TASK

TRANSFER_JSON = "transfer.json"
#: What a transfer run was started with, which its resume must match.
MANIFEST_JSON = "transfer_run.json"
#: What transfer.json holds for each run, and what each figure means.
TASK_FIGURES = {
    "run_dir": "the run's directory, relative to the transfer directory",
    "episodes": "episodes finished",
    "env_steps": "env steps spent (every grid's steps)",
    "env_steps_to_solve": "env steps until the trailing 100 episodes are first all solved (a "
    "trailing-100 solve rate of 1.0; summary.json's key of that name); null if never",
    "episodes_to_solve": "the episode (1-based) at which that happens; null if never (not "
    "summary.json's episodes_to_solve, the episode from which the trailing-20 solve rate "
    "stays at 0.95 or more)",
    "env_steps_to_reward90": "env steps until the trailing-100 mean task reward first reaches "
    "90% of the most an episode can collect (most_task_reward: 2.7 of 3 on Key-Door-Treasure, "
    "0.9 of 1 on FourRooms); null if never",
    "episodes_to_reward90": "the episode (1-based) at which that happens; null if never",
    "env_steps_floor": "the optimal steps of the run's first 100 episodes, summed: no run of "
    "these episodes reaches either trailing-100 figure in fewer env steps (a run of several "
    "grids spends more: the others' unfinished episodes); null if fewer ran",
    "final100_reward": "mean task reward of the last 100 episodes (summary.json)",
    "final100_solve_rate": "solve rate of the last 100 episodes (summary.json)",
    "final100_steps_ratio": "mean steps / optimal steps of the last 100 episodes (summary.json)",
    "options": "options registered at the end, exploration options included",
    "wall_s": "the run's wall time in seconds",
}

#: ``on_start(position, variant, trainer)``: called before each run trains, after what it takes
#: over is loaded; ``position`` is the task's place in the sequence (0 the first),
#: ``variant`` "first" (the first task), "transfer" or "scratch".
StartHook = Callable[[int, str, HRLTrainer], None]


# ------------------------------------------------------------------------------- configs
def transfer_capacity(config: TrainConfig, tasks: int) -> int:
    """The option capacity of every run of a transfer over ``tasks`` tasks.

    ``manager.capacity`` when it is set. Otherwise one task's bound
    (:meth:`~torchrl_hrl.experiment.ManagerConfig.option_capacity`) plus, for every further
    task, room for a whole new set of task options (each task event seen from three regions):
    a kept registry holds the task options of every task before, while the navigation options
    stay those of one world (one task's bound counts four per region id, of which the
    connected compression's empty parts use none).
    """
    if config.manager.capacity is not None:
        return config.manager.capacity
    num_regions = make_compression(config).num_regions
    num_events = task_shape(config).num_stages
    one_task = config.manager.option_capacity(num_regions, num_events)
    return one_task + (tasks - 1) * 3 * num_events


def task_configs(
    config: TrainConfig,
    tasks: int,
    task_stride: int = 1,
    env_ids: list[str] | None = None,
    maps: list[str] | None = None,
) -> list[TrainConfig]:
    """The config of each task: ``config`` with the env of the task as its family names it
    (:meth:`~torchrl_hrl.envs.family.EnvConfig.task_envs`: on the grid families ``env.task`` =
    the first task, 0 when null, plus ``i * task_stride``; on gymnasium the i-th of
    ``env_ids``; on Key-Door-Treasure maps the i-th of ``maps``), and the capacity of
    :func:`transfer_capacity` for the first task's env, written out so that every run's
    checkpoint rebuilds its networks. ``ValueError`` (naming the key) for a config that
    cannot transfer."""
    envs = check_transfer(config, tasks, task_stride, env_ids, maps)
    first = dataclasses.replace(config, env=envs[0])
    manager = dataclasses.replace(config.manager, capacity=transfer_capacity(first, tasks))
    return [
        dataclasses.replace(
            config,
            env=env,
            manager=manager,
            resume=None,  # the transfer directory's; each run finds its own checkpoint
            overwrite=False,
        )
        for env in envs
    ]


# ------------------------------------------------------------------------------- carrying over
def carry_over(
    previous: HRLUpdater, episodes: int, updater: HRLUpdater, switches: TransferConfig
) -> None:
    """Loads into ``updater`` (a fresh task's) what ``switches`` keep of ``previous`` (the task
    before, which finished ``episodes`` episodes); the kept registry's options go dormant."""
    state, agent = previous.state_dict(), updater.agent
    if switches.keep_registry:
        agent.registry.load_state_dict(state["registry"])
        kinds = (TASK,) if switches.keep_navigation else (NAVIGATION, TASK)
        agent.registry.make_dormant(kinds)
    # the workers and the manager hold the registry as a submodule: their states carry a copy
    # of the old one, which must neither undo make_dormant nor bring back a registry not kept
    if switches.keep_networks:
        _load_but_registry(agent.workers, state["workers"], agent.registry)
    if switches.keep_optimizer:
        updater.optimizer.load_state_dict(state["optimizer"])
    # the kept parts' option layers and optimiser rows, matched to each other and the registry
    updater.fit_option_storage(loaded=True)
    if switches.keep_buffer:
        updater.buffer.load_state_dict(state["buffer"])
    if switches.keep_manager:
        _load_but_registry(agent.manager, state["manager"], agent.registry)
        updater.episode_offset = previous.episode_offset + episodes


def _load_but_registry(module: torch.nn.Module, state: dict, registry: torch.nn.Module) -> None:
    """``module.load_state_dict(state)``, the entries of its submodule ``registry`` (under every
    path it is reached by) keeping their current values."""
    prefixes = tuple(
        f"{name}." for name, sub in module.named_modules(remove_duplicate=False) if sub is registry
    )
    current = module.state_dict()
    module.load_state_dict(
        {k: current[k] if k.startswith(prefixes) else v for k, v in state.items()}
    )


# ------------------------------------------------------------------------------- figures
def run_figures(log: EpisodeLog, summary: dict, run_dir: str, most_reward: int) -> dict:
    """The :data:`TASK_FIGURES` of one finished run from its episode log and summary;
    ``most_reward`` is the most task reward of an episode (:func:`most_task_reward`)."""
    if log.count:
        solved, reward = log.column("solved"), log.column("task_reward")
        env_steps = log.column("env_steps")
        solve = first_trailing_episode(solved, torch.zeros_like(solved), window=WINDOW)
        reward90 = first_trailing_mean(reward, REWARD_FRACTION * most_reward)
        optimal = log.column("optimal_steps")
        floor = int(optimal[:WINDOW].sum()) if log.count >= WINDOW else None
    else:
        solve = reward90 = floor = None
    figures = {
        "run_dir": run_dir,
        "episodes": summary["episodes"],
        "env_steps": summary["env_steps"],
        "env_steps_to_solve": summary["env_steps_to_solve"],
        "episodes_to_solve": solve,
        "env_steps_to_reward90": None if reward90 is None else int(env_steps[reward90 - 1]),
        "episodes_to_reward90": reward90,
        "env_steps_floor": floor,
        **{key: summary[key] for key in ("final100_reward", "final100_solve_rate")},
        "final100_steps_ratio": summary["final100_steps_ratio"],
        "options": summary["options"],
        "wall_s": summary["wall_s"],
    }
    return figures


# ------------------------------------------------------------------------------- directory
def manifest(config: TrainConfig, tasks: int, task_stride: int, switches: TransferConfig) -> dict:
    """What a transfer run is started with (:data:`MANIFEST_JSON`); its resume must match."""
    config = dataclasses.replace(config, resume=None, overwrite=False)
    return {
        "tasks": tasks,
        "task_stride": task_stride,
        "switches": dataclasses.asdict(switches),
        "config": dataclasses.asdict(config),
    }


#: The behaviour of switches added after transfer directories were first written, for a
#: manifest written before them (``keep_navigation``: every kept option went dormant).
SWITCHES_BEFORE_THEY_EXISTED = {"keep_navigation": False}


#: Where a transfer run files its runs: task<i>/, with transfer/ and scratch/ inside from the
#: second task on.
LAYOUT = NestedLayout(
    what="transfer run",
    manifest=MANIFEST_JSON,
    result=TRANSFER_JSON,
    folders="task[0-9]*",
    sub_runs=("transfer", "scratch"),
)


def _occupied(run_dir: Path) -> str:
    if (run_dir / TRANSFER_JSON).exists():
        return "a finished transfer run"
    return f"an unfinished transfer run; resume={run_dir} continues it"


def open_transfer_directory(
    run_dir: Path, started_with: dict, *, overwrite: bool, resume: bool
) -> RunLock:
    """Locks ``run_dir`` for one transfer run
    (:func:`~torchrl_hrl.experiment.nested_runs.open_nested_directory`): a fresh run refuses a
    directory holding a transfer run unless ``overwrite``, which removes it, and writes
    ``started_with`` as :data:`MANIFEST_JSON`; a resumed one needs an unfinished run whose
    manifest equals ``started_with``. The caller releases the lock."""
    return open_nested_directory(
        run_dir,
        LAYOUT,
        started_with,
        overwrite=overwrite,
        resume=resume,
        check_resumable=_check_resumable,
        occupied=_occupied,
    )


def _check_resumable(run_dir: Path, started_with: dict) -> None:
    """:class:`~torchrl_hrl.experiment.RunDirectoryError` unless ``run_dir`` holds an unfinished
    transfer run started with ``started_with``."""
    if (run_dir / TRANSFER_JSON).exists():
        raise RunDirectoryError(f"{run_dir}: holds a finished transfer run; nothing to resume")
    try:
        saved = json.loads((run_dir / MANIFEST_JSON).read_text())
    except FileNotFoundError:
        raise RunDirectoryError(f"{run_dir}: no {MANIFEST_JSON} to resume from") from None
    except json.JSONDecodeError:
        raise RunDirectoryError(f"{run_dir}/{MANIFEST_JSON}: not valid JSON") from None
    if isinstance(saved.get("switches"), dict):
        # switches added since the run started: what the code did before they existed
        saved["switches"] = SWITCHES_BEFORE_THEY_EXISTED | saved["switches"]
    changed = first_difference(saved, started_with)
    if changed is not None:
        raise RunDirectoryError(
            f"{run_dir}: {changed} differs from the stopped transfer run's ({MANIFEST_JSON}); a "
            "transfer run resumes unchanged"
        )


# ------------------------------------------------------------------------------- the run
def _trainer(config: TrainConfig, run_dir: Path, *, resume: bool) -> tuple[HRLTrainer, bool]:
    """The trainer of one run of a transfer directory and whether it continues a checkpoint:
    on resume, a run that wrote one continues from it (a finished one ends at once); a run
    stopped before its first is started again from nothing."""
    if resume and (run_dir / CHECKPOINT_NAME).is_file():
        continued = dataclasses.replace(config, resume=str(run_dir))
        return HRLTrainer.from_config(continued, run_dir), True
    remove_nested_run(run_dir)
    return HRLTrainer.from_config(config, run_dir), False


def run_transfer(
    config: TrainConfig,
    tasks: int,
    run_dir: str | Path,
    switches: TransferConfig | None = None,
    *,
    task_stride: int = 1,
    on_start: StartHook | None = None,
) -> dict:
    """Trains ``tasks`` tasks of ``config``'s world in sequence (``env.task + i *
    task_stride``; on gymnasium the ids ``switches.env_ids``, on Key-Door-Treasure maps the
    files ``switches.maps``), each from the learner of the one
    before as ``switches`` say (default: :class:`TransferConfig`'s), and each again from
    scratch; writes ``transfer.json`` into ``run_dir`` and returns what it holds.

    ``run_dir`` is locked for the run and refused when it holds a transfer run, unless
    ``config.overwrite``. With ``config.resume`` (the directory of a stopped transfer run,
    which then replaces ``run_dir``) the run continues where it stopped and ends as the
    uninterrupted one would. Raises ``ValueError`` (one line, naming the key) for a config that
    cannot transfer, :class:`~torchrl_hrl.experiment.RunDirectoryError` for the directory or a
    changed setting on resume, and whatever a run raises
    (:class:`~torchrl_hrl.experiment.TrainingInterrupted`,
    :class:`~torchrl_hrl.experiment.NonFiniteUpdateError`): then ``transfer.json`` is not
    written and the finished runs and the stopped one's checkpoint stay.

    Examples:
        >>> from torchrl_hrl.experiment import KDTEnvConfig, TrainConfig
        >>> from torchrl_hrl.experiment.transfer import run_transfer
        >>> result = run_transfer(  # doctest: +SKIP
        ...     TrainConfig(env=KDTEnvConfig(size=16, num_envs=32)), 3, "runs/transfer-demo")
        >>> result["tasks"]["1"]["transfer"]["env_steps_to_solve"]  # doctest: +SKIP
    """
    switches = switches or TransferConfig()
    resume = config.resume is not None
    run_dir = Path(config.resume) if resume else Path(run_dir)
    configs = task_configs(config, tasks, task_stride, switches.env_ids, switches.maps)
    most_reward = most_task_reward(configs[0])  # tasks of one world share their task events
    started_with = manifest(config, tasks, task_stride, switches)
    lock = open_transfer_directory(run_dir, started_with, overwrite=config.overwrite, resume=resume)
    try:
        results: dict[str, dict] = {}
        previous, previous_episodes = None, 0
        for index, task_config in enumerate(configs):
            task_dir = f"task{index}"
            if index == 0:
                trainer, _ = _trainer(task_config, run_dir / task_dir, resume=resume)
                if on_start is not None:
                    on_start(index, "first", trainer)
                figures = run_figures(trainer.episodes, trainer.train(), task_dir, most_reward)
                results[str(index)] = {"transfer": figures, "scratch": figures}
                previous, previous_episodes = trainer.updater, trainer.episodes.count
                continue
            entry = {}
            for variant in ("transfer", "scratch"):
                sub_dir = f"{task_dir}/{variant}"
                trainer, continued = _trainer(task_config, run_dir / sub_dir, resume=resume)
                if variant == "transfer" and not continued:
                    carry_over(previous, previous_episodes, trainer.updater, switches)
                    if trainer.syncs_weights:
                        trainer.collector.update_policy_weights_()
                if on_start is not None:
                    on_start(index, variant, trainer)
                entry[variant] = run_figures(
                    trainer.episodes, trainer.train(), sub_dir, most_reward
                )
                if variant == "transfer":
                    previous, previous_episodes = trainer.updater, trainer.episodes.count
            results[str(index)] = entry
        result = {
            "first_task": configs[0].env.task_label(),
            "env_tasks": [task_config.env.task_label() for task_config in configs],
            "most_task_reward": most_reward,
            "tasks": results,
            "switches": dataclasses.asdict(switches),
            "option_capacity": configs[0].manager.capacity,
            "figures": TASK_FIGURES,
            "config": dataclasses.asdict(config),
        }
        write_json(run_dir / TRANSFER_JSON, result)
    finally:
        lock.release()
    return result
