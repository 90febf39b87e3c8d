"""Key-Door-Treasure environments, their action/event/stage codes, the state compressions and
the stage-change events that let other envs use the method.

MiniGrid lives in submodules, imported on demand (``minigrid`` costs a quarter second to
import): :mod:`torchrl_hrl.envs.minigrid_env` (state observation, layouts, the batched TorchRL
env) and :mod:`torchrl_hrl.envs.minigrid_shortest_path` (fewest actions to the goal)."""

from torchrl_hrl.envs.codes import Action, Stage, TaskEvent
from torchrl_hrl.envs.compression import (
    CallableCompression,
    RegionCompression,
    StateCompression,
)
from torchrl_hrl.envs.connected_compression import ConnectedRegionCompression, block_parts
from torchrl_hrl.envs.dynamics import KeyDoorTreasureConfig, KeyDoorTreasureDynamics
from torchrl_hrl.envs.env_row_index import EnvRowIndex
from torchrl_hrl.envs.gym_env import KeyDoorTreasureGymEnv, register_envs
from torchrl_hrl.envs.key_door_treasure import KeyDoorTreasureEnv
from torchrl_hrl.envs.progress_reward import ProgressReward
from torchrl_hrl.envs.shortest_path import grid_distances, start_cost_map
from torchrl_hrl.envs.stage_events import StageEvents

register_envs()

__all__ = [
    "Action",
    "CallableCompression",
    "ConnectedRegionCompression",
    "EnvRowIndex",
    "KeyDoorTreasureConfig",
    "KeyDoorTreasureDynamics",
    "KeyDoorTreasureEnv",
    "KeyDoorTreasureGymEnv",
    "ProgressReward",
    "RegionCompression",
    "Stage",
    "StageEvents",
    "StateCompression",
    "TaskEvent",
    "block_parts",
    "grid_distances",
    "register_envs",
    "start_cost_map",
]
