"""The figures a run is judged by, computed from its episode log."""

from __future__ import annotations

import math

import torch

from torchrl_hrl.experiment.episodes import EpisodeLog

#: The steps ratio that counts as learnt (the targets of docs/RESULTS.md).
TARGET_RATIO = 1.5
#: Episodes of the trailing windows of ``env_steps_to_solve`` and ``env_steps_to_reward90``.
WINDOW = 100
#: The share of the most task reward of an episode that ``env_steps_to_reward90`` waits for
#: (the figure of Steccanella et al. 2020: a 100-episode mean return of 90% of the maximum).
REWARD_FRACTION = 0.9


def episodes_to_solve(
    solved: torch.Tensor, window: int = 20, threshold: float = 0.95
) -> int | None:
    """First episode (1-based) from which the trailing ``window``-episode solve rate stays at or
    above ``threshold`` to the end of the run; ``None`` if it never does.

    The rate at episode ``i`` is the mean of ``solved`` over episodes ``i - window + 1 .. i``, so
    it is defined from episode ``window`` on.
    """
    if solved.numel() < window:
        return None
    rates = solved.double().unfold(0, window, 1).mean(-1)  # rates[j] ends at episode j + window
    failing = (rates < threshold).nonzero()
    if failing.numel() == 0:
        return window
    last_fail = int(failing[-1])
    if last_fail == rates.numel() - 1:
        return None
    return last_fail + 1 + window


def first_trailing_episode(
    solved: torch.Tensor,
    ratio: torch.Tensor,
    *,
    window: int = 100,
    max_ratio: float = math.inf,
) -> int | None:
    """First episode (1-based) at which the trailing ``window`` episodes are all solved and
    their mean steps ratio is at most ``max_ratio``; ``None`` if none is. Unlike
    :func:`episodes_to_solve` the run need not stay there: this is when it first got there,
    the figure that compares agents by the env steps they needed."""
    if solved.numel() < window:
        return None
    all_solved = solved.double().unfold(0, window, 1).min(-1).values >= 1
    good = all_solved & (ratio.double().unfold(0, window, 1).mean(-1) <= max_ratio)
    hits = good.nonzero()
    return int(hits[0]) + window if hits.numel() else None


def first_trailing_mean(values: torch.Tensor, threshold: float, window: int = WINDOW) -> int | None:
    """First episode (1-based) at which the mean of ``values`` over the trailing ``window``
    episodes reaches ``threshold``; ``None`` if it never does (or fewer episodes ran)."""
    if values.numel() < window:
        return None
    sums = values.double().unfold(0, window, 1).sum(-1)
    hits = (sums >= threshold * window - 1e-6).nonzero()  # 2.7 is not exact in binary
    return int(hits[0]) + window if hits.numel() else None


def summarise(
    log: EpisodeLog,
    *,
    env_steps: int,
    wall_s: float,
    final: int = 100,
    most_task_reward: int | None = None,
) -> dict:
    """``summary.json`` figures: final-``final`` means, solve rate, steps ratio, solve episode,
    and the env steps at which the trailing 100 episodes were first all solved
    (``env_steps_to_solve``) and also at most 1.5x the optimal steps
    (``env_steps_to_ratio``); with ``most_task_reward``, the env steps at which the trailing
    100 episodes' mean task reward first reached 90% of it (``env_steps_to_reward90``, the
    paper's figure); ``None`` where never (and every figure of a run that finished no
    episode)."""
    reward90 = {} if most_task_reward is None else {"env_steps_to_reward90": None}
    if log.count == 0:  # an env-step budget spent before any episode ended
        figures = ("reward", "steps", "steps_ratio", "solve_rate")
        return {
            "episodes": 0,
            "env_steps": int(env_steps),
            "wall_s": round(float(wall_s), 3),
            **{f"final100_{name}": None for name in figures},
            "episodes_to_solve": None,
            "env_steps_to_solve": None,
            "env_steps_to_ratio": None,
            **reward90,
        }
    tail = slice(max(log.count - final, 0), log.count)
    steps = log.column("steps")
    ratio = steps / log.column("optimal_steps").clamp_min(1)
    solved = log.column("solved")
    # rows of a run resumed from before the env_steps column have no env-step figures
    env_steps_at = log.column("env_steps") if all("env_steps" in r for r in log.rows) else None
    if most_task_reward is not None:
        episode = first_trailing_mean(log.column("task_reward"), REWARD_FRACTION * most_task_reward)
        at = None if episode is None or env_steps_at is None else int(env_steps_at[episode - 1])
        reward90 = {"env_steps_to_reward90": at}
    return {
        "episodes": log.count,
        "env_steps": int(env_steps),
        "wall_s": round(float(wall_s), 3),
        "final100_reward": round(float(log.column("task_reward")[tail].mean()), 4),
        "final100_steps": round(float(steps[tail].mean()), 3),
        "final100_steps_ratio": round(float(ratio[tail].mean()), 4),
        "final100_solve_rate": round(float(solved[tail].mean()), 4),
        "episodes_to_solve": episodes_to_solve(solved),
        **{
            f"env_steps_to_{name}": None
            if episode is None or env_steps_at is None
            else int(env_steps_at[episode - 1])
            for name, episode in (
                ("solve", first_trailing_episode(solved, ratio)),
                ("ratio", first_trailing_episode(solved, ratio, max_ratio=TARGET_RATIO)),
            )
        },
        **reward90,
    }
