"""Many seeds in one process: a seed group trains one run of a config per seed, one after the
other, each in a run directory of its own inside the group's::

    seed0/           the run of seed 0 (episodes.csv, summary.json, checkpoint.pt, config.yaml,
                     logs/), as ``recipes/train.py seed=0`` writes it; ``resume=<group>/seed0``
                     continues it alone
    seed1/
    ...
    group_run.json   what the group was started with (its seeds and config); its resume must match
    group.json       per seed the run's figures (GROUP_FIGURES); per figure the median over the
                     seeds that reached it, with a 95% bootstrap interval

A run of a group is the run of its seed alone, episode for episode: each is built and seeded by
:meth:`~torchrl_hrl.experiment.Trainer.from_config`, which sets torch's stream from the seed,
and its env draws from generators of its own (tests/test_seed_group.py runs seed 3 alone, in a
group of one and after another seed). Any agent kind groups, the flat baselines too.

A stopped group continues with ``config.resume`` set to its directory: a finished run ends at
once, a run with a checkpoint continues from it, one stopped before its first checkpoint starts
again, the others start; nothing of ``group_run.json`` may have changed but the keys that do
not change what a run computes (:data:`~torchrl_hrl.experiment.run_directory.UNDIGESTED_KEYS`).

The runs share no tensor: they train in turn, so a group costs the sum of its runs less the
interpreter's start-up and imports of every run after the first (docs/BENCHMARKS.md, "Seeds in
one process", measures it).
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from pathlib import Path

import numpy as np

from torchrl_hrl.experiment.bootstrap import bootstrap_interval
from torchrl_hrl.experiment.checkpoint import CHECKPOINT_NAME
from torchrl_hrl.experiment.config import TrainConfig
from torchrl_hrl.experiment.nested_runs import (
    NestedLayout,
    first_difference,
    open_nested_directory,
    write_json,
)
from torchrl_hrl.experiment.run_directory import (
    RunDirectoryError,
    RunLock,
    digested,
    open_run_directory,
)
from torchrl_hrl.experiment.trainer import Trainer

GROUP_JSON = "group.json"
#: What a group was started with, which its resume must match.
MANIFEST_JSON = "group_run.json"
#: The summary.json figures group.json gathers per seed, each with its median and interval.
GROUP_FIGURES = (
    "episodes",
    "env_steps",
    "final100_reward",
    "final100_solve_rate",
    "final100_steps_ratio",
    "episodes_to_solve",
    "env_steps_to_solve",
    "env_steps_to_reward90",
    "wall_s",
)

#: ``on_start(seed, config, trainer)``: called before each run trains (after a checkpoint it
#: continues is loaded), with the run's own config.
StartHook = Callable[[int, TrainConfig, Trainer], None]


def seed_dir(seed: int) -> str:
    """The directory of ``seed``'s run inside its group's."""
    return f"seed{seed}"


def manifest(config: TrainConfig, seeds: list[int], *, batched: bool = False) -> dict:
    """What a group is started with (:data:`MANIFEST_JSON`); a batched group's says so."""
    config = dataclasses.replace(config, resume=None, overwrite=False)
    started = {"seeds": list(seeds), "config": dataclasses.asdict(config)}
    return started | ({"batched": True} if batched else {})


#: Where a seed group files its runs: seed<k>/ per seed.
LAYOUT = NestedLayout(
    what="seed group",
    manifest=MANIFEST_JSON,
    result=GROUP_JSON,
    folders="seed[0-9]*",
    own_files=(CHECKPOINT_NAME,),  # a batched group's (torchrl_hrl/experiment/batched_group.py)
)


def open_group_directory(
    group_dir: Path, started_with: dict, *, overwrite: bool, resume: bool
) -> RunLock:
    """Locks ``group_dir`` for one group
    (:func:`~torchrl_hrl.experiment.nested_runs.open_nested_directory`): a fresh group refuses
    a directory holding a group unless ``overwrite``, which removes it (the runs' own files,
    nothing of the user's), and writes ``started_with`` as :data:`MANIFEST_JSON`; a resumed one
    needs a manifest that matches ``started_with``. The caller releases the lock."""
    return open_nested_directory(
        group_dir,
        LAYOUT,
        started_with,
        overwrite=overwrite,
        resume=resume,
        check_resumable=_check_resumable,
        occupied=lambda directory: f"a seed group; resume={directory} continues it",
    )


def _started_with(group_dir: Path) -> dict:
    """``group_dir``'s manifest; :class:`~torchrl_hrl.experiment.RunDirectoryError` (one line)
    when there is none or it is not one."""
    try:
        saved = json.loads((group_dir / MANIFEST_JSON).read_text())
    except FileNotFoundError:
        raise RunDirectoryError(f"{group_dir}: no {MANIFEST_JSON} to resume from") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        raise RunDirectoryError(f"{group_dir}/{MANIFEST_JSON}: not valid JSON") from None
    seeds = saved.get("seeds") if isinstance(saved, dict) else None
    valid_seeds = isinstance(seeds, list) and all(type(seed) is int for seed in seeds)
    if not valid_seeds or not seeds or not isinstance(saved.get("config"), dict):
        raise RunDirectoryError(f"{group_dir}/{MANIFEST_JSON}: not a seed group's manifest")
    return saved


def started_seeds(group_dir: Path) -> list[int]:
    """The seeds of the group in ``group_dir`` (its manifest's): what ``resume=<group dir>``
    alone continues."""
    return _started_with(Path(group_dir))["seeds"]


def started_batched(group_dir: Path) -> bool:
    """Whether the group in ``group_dir`` was started batched (its manifest says so)."""
    return bool(_started_with(Path(group_dir)).get("batched", False))


def _check_resumable(group_dir: Path, started_with: dict) -> None:
    """:class:`~torchrl_hrl.experiment.RunDirectoryError` unless ``group_dir``'s manifest
    matches ``started_with`` in every key a run's digest reads, and in how it trains."""
    saved = _started_with(group_dir)
    saved = {
        "seeds": saved["seeds"],
        "config": digested(saved["config"]),
        "batched": saved.get("batched", False),
    }
    current = {
        "seeds": started_with["seeds"],
        "config": digested(started_with["config"]),
        "batched": started_with.get("batched", False),
    }
    changed = first_difference(saved, current)
    if changed is not None:
        raise RunDirectoryError(
            f"{group_dir}: {changed} differs from the stopped group's ({MANIFEST_JSON}); a seed "
            "group resumes unchanged"
        )


def group_figures(summaries: dict[int, dict]) -> dict:
    """Per figure of :data:`GROUP_FIGURES`: the median over the seeds that have it (not null),
    its 95% percentile bootstrap interval, and how many seeds that is."""
    figures = {}
    for name in GROUP_FIGURES:
        values = [summary[name] for summary in summaries.values() if summary.get(name) is not None]
        if not values:
            figures[name] = {"median": None, "low": None, "high": None, "seeds": 0}
            continue
        low, high = bootstrap_interval(values, np.median)
        median = float(np.median(values))
        figures[name] = {"median": median, "low": low, "high": high, "seeds": len(values)}
    return figures


def _run_config(config: TrainConfig, seed: int, run_dir: Path, *, resume: bool) -> TrainConfig:
    """``seed``'s config, continuing its checkpoint when the group resumes and it has one."""
    continued = resume and (run_dir / CHECKPOINT_NAME).is_file()
    return dataclasses.replace(
        config, seed=seed, resume=str(run_dir) if continued else None, overwrite=False
    )


def _train_in_turn(
    config: TrainConfig,
    seeds: list[int],
    group_dir: Path,
    *,
    resume: bool,
    on_start: StartHook | None,
) -> dict[int, dict]:
    """Each seed's run in turn, each in its own run directory (locked while it trains);
    returns their summaries."""
    summaries = {}
    for seed in seeds:
        run_dir = group_dir / seed_dir(seed)
        run_config = _run_config(config, seed, run_dir, resume=resume)
        continued = run_config.resume is not None
        # a resumed group starts again a run stopped before its first checkpoint
        run_lock = open_run_directory(run_dir, resume=continued, overwrite=resume and not continued)
        try:
            trainer = Trainer.from_config(run_config, run_dir)
            if on_start is not None:
                on_start(seed, run_config, trainer)
            summaries[seed] = trainer.train()
        finally:
            run_lock.release()
    return summaries


def run_group(
    config: TrainConfig,
    seeds: list[int],
    group_dir: str | Path,
    *,
    on_start: StartHook | None = None,
    batched: bool = False,
) -> dict:
    """Trains one run of ``config`` per seed of ``seeds``, in turn, in ``group_dir``
    (``config.seed`` is unread); writes ``group.json`` and returns what it holds. ``batched``
    with more than one seed: all runs at once, through one learner
    (:mod:`~torchrl_hrl.experiment.batched_group`; ``on_start`` is not called).

    ``group_dir`` is locked for the group, and refused when it holds one, unless
    ``config.overwrite``. With ``config.resume`` (the directory of a stopped group, which then
    replaces ``group_dir``) the group continues where it stopped and ends as the uninterrupted
    one would. Raises :class:`~torchrl_hrl.experiment.RunDirectoryError` for the directory or
    a changed setting on resume, and whatever a run raises
    (:class:`~torchrl_hrl.experiment.TrainingInterrupted`,
    :class:`~torchrl_hrl.experiment.NonFiniteUpdateError`): then ``group.json`` is not
    written and the finished runs and the stopped one's checkpoint stay.

    Examples:
        >>> from torchrl_hrl.experiment import TrainConfig
        >>> from torchrl_hrl.experiment.seed_group import run_group
        >>> result = run_group(TrainConfig(), [0, 1, 2], "runs/group-demo")  # doctest: +SKIP
        >>> result["figures"]["final100_solve_rate"]["median"]  # doctest: +SKIP
    """
    resume = config.resume is not None
    group_dir = Path(config.resume) if resume else Path(group_dir)
    batched = batched and len(seeds) > 1  # one seed: the run alone, exactly
    if batched:
        from torchrl_hrl.experiment.batched_group import check_batchable, run_batched

        check_batchable(config)  # before anything is written
    started_with = manifest(config, seeds, batched=batched)
    lock = open_group_directory(group_dir, started_with, overwrite=config.overwrite, resume=resume)
    try:
        if batched:
            summaries = run_batched(config, seeds, group_dir, resume=resume)
        else:
            summaries = _train_in_turn(config, seeds, group_dir, resume=resume, on_start=on_start)
        summaries = {
            seed: {name: summary.get(name) for name in GROUP_FIGURES}
            for seed, summary in summaries.items()
        }
        result = {
            "seeds": list(seeds),
            "runs": {seed_dir(seed): figures for seed, figures in summaries.items()},
            "figures": group_figures(summaries),
            "config": dataclasses.asdict(dataclasses.replace(config, resume=None)),
        }
        write_json(group_dir / GROUP_JSON, result)
    finally:
        lock.release()
    return result
