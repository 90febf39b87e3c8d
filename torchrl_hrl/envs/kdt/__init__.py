"""Key-Door-Treasure: the batched TorchRL env, its rules and dynamics, its action, event and
stage codes, the fewest-steps yardstick and the gymnasium front end (whose ids this registers)."""

from torchrl_hrl.envs.kdt.codes import Action, Cell, Stage, TaskEvent
from torchrl_hrl.envs.kdt.dynamics import KeyDoorTreasureConfig, KeyDoorTreasureDynamics
from torchrl_hrl.envs.kdt.env import KeyDoorTreasureEnv
from torchrl_hrl.envs.kdt.gym import KeyDoorTreasureGymEnv, register_envs

register_envs()

__all__ = [
    "Action",
    "Cell",
    "KeyDoorTreasureConfig",
    "KeyDoorTreasureDynamics",
    "KeyDoorTreasureEnv",
    "KeyDoorTreasureGymEnv",
    "Stage",
    "TaskEvent",
]
