"""The transforms that give a gymnasium-style env what the method reads: task events from its
integer ``stage``, the progress reward, and a step counter (shared by the MiniGrid and gymnasium
families, and by any family of such an env)."""

from __future__ import annotations

from torchrl.envs import EnvBase, StepCounter, Transform

from torchrl_hrl import keys
from torchrl_hrl.envs.gym.progress_reward import ProgressReward
from torchrl_hrl.envs.gym.stage_events import StageEvents


def stage_transforms(
    base: EnvBase, *, num_stages: int, reward: str, max_steps: int, env_id: str
) -> list[Transform]:
    """The transforms a gymnasium-style ``base`` needs under the method: task events from the
    stage, the progress reward (``reward="progress"``), and a step counter where the env has
    none (it also truncates at ``max_steps``). Shared by the MiniGrid and gymnasium families."""
    observed = set(base.observation_spec.keys())
    events = StageEvents(num_stages)
    transforms: list[Transform] = [events]
    if reward == "progress":
        if keys.PROGRESS not in observed:
            raise ValueError(
                f"env.reward=progress: env.id={env_id} does not observe {keys.PROGRESS!r} "
                "(the highest stage of the episode); set env.reward=native"
            )
        transforms.append(ProgressReward(events.goal_event))
    if keys.ELAPSED_STEPS not in observed:
        transforms.append(StepCounter(max_steps=max_steps, step_count_key=keys.ELAPSED_STEPS))
    return transforms
