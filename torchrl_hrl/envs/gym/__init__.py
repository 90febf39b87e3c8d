"""Any gymnasium env as a batched TorchRL env, and the transforms that give it what the method
reads: task events from a change of stage, and a progress reward."""

from torchrl_hrl.envs.gym.batch import batched_gym_env
from torchrl_hrl.envs.gym.progress_reward import ProgressReward
from torchrl_hrl.envs.gym.stage_events import StageEvents
from torchrl_hrl.envs.gym.task_transforms import stage_transforms

__all__ = ["ProgressReward", "StageEvents", "batched_gym_env", "stage_transforms"]
