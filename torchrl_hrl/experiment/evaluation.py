"""Greedy evaluation of a run's checkpoint."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_hrl import keys
from torchrl_hrl.experiment.build import Agent, make_agent, make_env
from torchrl_hrl.experiment.checkpoint import CHECKPOINT_NAME, CheckpointError, load_checkpoint
from torchrl_hrl.experiment.config import TrainConfig
from torchrl_hrl.experiment.episodes import EpisodeLog


def read_checkpoint(run_dir: str | Path) -> dict[str, Any]:
    """The checkpoint of a run directory; :class:`CheckpointError` (one line) when it is missing
    or unreadable."""
    return load_checkpoint(Path(run_dir) / CHECKPOINT_NAME)


def named_code(config: object) -> dict[str, str]:
    """The values of a config (as nested dicts) that name a module to import when its env is
    built: ``env.id`` ``"module:Id"`` (gymnasium imports the module) and ``env.compression``
    ``"module:function"``, by dotted key."""
    env = config.get("env") if isinstance(config, dict) else None
    if not isinstance(env, dict):
        return {}
    values = {f"env.{key}": env.get(key) for key in ("id", "compression")}
    return {key: value for key, value in values.items() if isinstance(value, str) and ":" in value}


def check_named_code(source: Path, saved: object, allowed: Mapping[str, str]) -> None:
    """Raises :class:`CheckpointError` (one line) unless every module the ``saved`` config names
    (:func:`named_code`) is named the same in ``allowed``, the user's own command line: anyone
    can write a checkpoint whose digest matches, so what it names is not trusted."""
    for key, value in named_code(saved).items():
        given = allowed.get(key)
        if given != value:
            said = "does not name it" if given is None else f"names {given}"
            raise CheckpointError(
                f"{source}: the checkpoint's {key}={value} names code to import and the command "
                f"line {said}; name the same {key} to trust it"
            )


def load_agent(
    run_dir: str | Path,
    *,
    num_envs: int,
    checkpoint: dict[str, Any] | None = None,
    allowed_code: Mapping[str, str] | None = None,
) -> tuple[TrainConfig, Agent, TransformedEnv]:
    """The trained agent of a run's checkpoint, and a fresh env of ``num_envs`` grids with the
    run's layout (it is drawn from the run's seed).

    ``checkpoint``: the run's checkpoint already read by :func:`read_checkpoint` (a caller that
    builds several agents reads it once, so they all come from the same file even while the run
    is still writing checkpoints). ``allowed_code``: the modules the caller trusts, by key (see
    :func:`check_named_code`); none by default. A checkpoint whose config or weights do not
    make an agent, or that names code not allowed, raises :class:`CheckpointError` naming the
    file.
    """
    state = read_checkpoint(run_dir) if checkpoint is None else checkpoint
    check_named_code(Path(run_dir) / CHECKPOINT_NAME, state.get("config"), allowed_code or {})
    try:
        config = TrainConfig.from_dict(state["config"])
        agent = make_agent(config)
        learner = state["learner"]
        agent.registry.load_state_dict(learner["registry"])
        agent.manager.load_state_dict(learner["manager"])
        agent.workers.load_state_dict(learner["workers"])
    except (KeyError, TypeError, ValueError, RuntimeError) as error:
        reason = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        raise CheckpointError(
            f"{Path(run_dir) / CHECKPOINT_NAME}: checkpoint does not hold a usable agent "
            f"({type(error).__name__}: {reason})"
        ) from None
    return config, agent, make_env(config, num_envs=num_envs)


def evaluate(
    run_dir: str | Path,
    *,
    episodes: int = 10,
    checkpoint: dict[str, Any] | None = None,
    allowed_code: Mapping[str, str] | None = None,
) -> list[dict]:
    """Greedy episodes (no epsilon, no exploration option, the most likely action) of a run's
    checkpoint, one per grid; returns their episode rows (as in ``episodes.csv``).
    ``allowed_code``: as :func:`load_agent`'s.

    Raises:
        ValueError: ``episodes`` is below 1.
        CheckpointError: the run's checkpoint is missing, unreadable or holds no usable agent.
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}.")
    config, agent, env = load_agent(
        run_dir, num_envs=episodes, checkpoint=checkpoint, allowed_code=allowed_code
    )
    # Step until every grid has finished its first episode (at most max_steps steps), resetting
    # the grids that finish (a finished grid is never stepped again); only each grid's first
    # episode is counted. A greedy agent on a small grid ends in tens of steps, so stopping
    # there rather than after max_steps is most of the evaluation's time.
    steps, finished = [], torch.zeros(episodes, dtype=torch.bool)
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        td = env.reset()
        for _ in range(config.env.max_steps):
            step, td = env.step_and_maybe_reset(agent.policy(td))
            steps.append(step)
            finished |= step.get(("next", keys.DONE)).reshape(episodes)
            if bool(finished.all()):
                break
    rollout = torch.stack(steps, dim=-1)
    done = rollout.get(("next", keys.DONE))
    first_done = done & (done.cumsum(-2) == 1)  # each grid's first episode only
    rollout.set(("next", keys.DONE), first_done)
    log = EpisodeLog(limit=episodes)
    log.record(rollout, wall_s=0.0)
    return log.rows
