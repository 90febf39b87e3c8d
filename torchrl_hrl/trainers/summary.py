"""The figures a run is judged by, computed from its episode log."""

from __future__ import annotations

import torch

from torchrl_hrl.trainers.episodes import EpisodeLog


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


def summarise(log: EpisodeLog, *, env_steps: int, wall_s: float, final: int = 100) -> dict:
    """``summary.json`` figures: final-``final`` means, solve rate, steps ratio, solve episode."""
    if log.count == 0:
        raise ValueError("cannot summarise a run with no finished episode")
    tail = slice(max(log.count - final, 0), log.count)
    steps = log.column("steps")
    ratio = steps / log.column("optimal_steps").clamp_min(1)
    solved = log.column("solved")
    return {
        "episodes": log.count,
        "env_steps": int(env_steps),
        "wall_s": round(float(wall_s), 3),
        "final100_reward": round(float(log.column("task_reward")[tail].mean()), 4),
        "final100_steps": round(float(steps[tail].mean()), 3),
        "final100_steps_ratio": round(float(ratio[tail].mean()), 4),
        "final100_solve_rate": round(float(solved[tail].mean()), 4),
        "episodes_to_solve": episodes_to_solve(solved),
    }
