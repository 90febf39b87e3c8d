"""MiniGrid as integer state observations, batched through TorchRL.

The hierarchical method compresses the agent's symbolic state (cell, carried object, doors), not
pixels, so the wrapper here reads that state off the unwrapped MiniGrid env instead of MiniGrid's
egocentric 7x7 image. :func:`make_minigrid_env` batches such grids into one TorchRL env.

**One seed convention.** Every ``seed`` of this module (:func:`make_minigrid_gym`,
:func:`make_minigrid_env`, :func:`layout_cells`, :func:`most_task_reward`, :func:`task_goal`,
:class:`LayoutSeeding`) is a *world* seed: under ``layout="per_run"`` the layout (walls, doors,
keys, goal, start and facing) that MiniGrid generates from :func:`layout_seed` ``(seed)``, so
``layout_cells(id, seed=s)`` describes the grid of ``make_minigrid_gym(id, seed=s)`` and of
every grid of ``make_minigrid_env(id, seed=s)``. Under ``per_run`` MiniGrid's grid is the
stream's only draw, so a seed given later to ``reset`` (gymnasium's, or TorchRL's ``set_seed``,
which gives sub-envs ``s, s + 1, ...``) changes nothing: the world stays. Under
``per_episode`` the seed starts the stream of layouts.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from enum import Enum
from functools import partial
from typing import Any

import gymnasium as gym
import minigrid  # noqa: F401  (registers the MiniGrid-* ids)
import numpy as np
import torch
from gymnasium import spaces
from minigrid.core.actions import Actions
from minigrid.core.constants import COLOR_TO_IDX, OBJECT_TO_IDX
from minigrid.core.world_object import Door, Goal, Key, Wall
from minigrid.envs import FourRoomsEnv
from minigrid.minigrid_env import MiniGridEnv
from torchrl.envs import EnvBase

from torchrl_hrl.envs.gym.batch import batched_gym_env
from torchrl_hrl.envs.kdt.dynamics import task_seed
from torchrl_hrl.envs.minigrid.doors import DoorState, door_state
from torchrl_hrl.envs.minigrid.shortest_path import fewest_actions

__all__ = [
    "DEFAULT_MAX_DOORS",
    "MINIGRID_ACTIONS",
    "TASK_ENVS",
    "grid_shape",
    "DoorState",
    "Layout",
    "LayoutSeeding",
    "MiniGridActionSubset",
    "MiniGridStateObservation",
    "door_state",
    "layout_seed",
    "layout_seeds",
    "make_minigrid_env",
    "make_minigrid_gym",
    "layout_cells",
    "most_task_reward",
    "task_goal",
]

DEFAULT_MAX_DOORS = 6  # LockedRoom and the 6-room MultiRoom levels have the most: 6 and 5
MINIGRID_ACTIONS = len(Actions)  # left, right, forward, pickup, drop, toggle, done
#: The MiniGrid envs with tasks (see :func:`task_goal`): their constructor takes the goal cell
#: and their ``_gen_grid`` draws the walls before it. In MiniGrid 3.3 only FourRooms does;
#: Empty takes a start but fixes its goal, DistShift, LavaGap and Crossing fix their goal, and
#: DoorKey, MultiRoom, KeyCorridor, LockedRoom and the rest draw walls, doors, keys and goal
#: from one stream with no position arguments.
TASK_ENVS = (FourRoomsEnv,)


def grid_shape(env_id: str) -> tuple[int, int]:
    """``(width, height)`` of a MiniGrid env id's grid, outer wall included."""
    base = gym.make(env_id, disable_env_checker=True).unwrapped
    if not isinstance(base, MiniGridEnv):
        raise ValueError(f"{env_id} is not a MiniGrid env")
    return base.width, base.height


class Layout(str, Enum):
    """When a grid's layout is drawn: once per run (the thesis protocol) or at every episode."""

    PER_RUN = "per_run"
    PER_EPISODE = "per_episode"


def layout_seeds(seed: int, num_envs: int) -> list[int]:
    """``num_envs`` seeds drawn from ``seed``; the i-th does not depend on ``num_envs``.

    The world seeds of the grids of :func:`make_minigrid_env` without ``share_layout``
    (``seed + i`` would give run 1's grid 0 the layout of run 0's grid 1).
    """
    return [int(s) for s in np.random.SeedSequence(seed).generate_state(num_envs)]


def layout_seed(seed: int) -> int:
    """The seed MiniGrid generates the layout of world ``seed`` from: ``layout_seeds(seed, 1)[0]``
    (the only place a world seed becomes one of MiniGrid's)."""
    return layout_seeds(seed, 1)[0]


class LayoutSeeding(gym.Wrapper):
    """Seeds MiniGrid's layout generator with world ``seed``'s :func:`layout_seed`: again at
    every reset (``per_run``) or at the first (``per_episode``).

    MiniGrid draws the grid, the agent's start and its direction from ``np_random`` in
    ``reset``, so resetting with the same seed regenerates the same episode start; resetting
    without one draws a new layout. Under ``per_run`` every reset restarts ``np_random``
    (which only matters for envs that also draw from it while stepping, DynamicObstacles;
    DoorKey, FourRooms and MultiRoom do not), and a seed passed to :meth:`reset` is ignored:
    it would move the world, which TorchRL's ``set_seed`` and gymnasium's vector envs would then
    split into one per sub-env. Under ``per_episode`` it starts the stream of layouts anew, as
    a new wrapper with that seed would.
    """

    def __init__(self, env: gym.Env, *, layout: Layout | str, seed: int) -> None:
        super().__init__(env)
        if layout not in {member.value for member in Layout}:
            raise ValueError(
                f"layout must be one of {[member.value for member in Layout]}, got {layout!r}"
            )
        self.layout = Layout(layout)
        self.layout_seed = layout_seed(seed)
        self._seeded = False

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        if seed is not None and self.layout is Layout.PER_EPISODE:
            self.layout_seed, self._seeded = layout_seed(seed), False
        if self.layout is Layout.PER_RUN or not self._seeded:
            self._seeded = True
            return self.env.reset(seed=self.layout_seed, options=options)
        return self.env.reset(options=options)


class MiniGridStateObservation(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """MiniGrid's agent state as integer observations, in place of the egocentric image.

    ## Observation Space

    A ``Dict`` of int64 entries, read from ``env.unwrapped`` after every reset and step:

    | Key              | Space                        | Value                                  |
    |------------------|------------------------------|----------------------------------------|
    | `position`       | `Box(0, (W-1, H-1), (2,))`   | `agent_pos` as (x, y)                  |
    | `direction`      | `Discrete(4)`                | `agent_dir`: 0 E, 1 S, 2 W, 3 N        |
    | `carrying`       | `Discrete(12)`               | 0 nothing, else 1 + `OBJECT_TO_IDX`    |
    | `carrying_color` | `Discrete(7)`                | 0 nothing, else 1 + `COLOR_TO_IDX`     |
    | `door_state`     | `MultiDiscrete([4] * max_doors)` | a :class:`DoorState` per door slot |
    | `doors_open`     | `Discrete(max_doors + 1)`    | how many doors are open                |
    | `stage`          | `Discrete(2 * max_doors + 1)` | sub-goals reached (see below)          |
    | `progress`       | `Discrete(2 * max_doors + 1)` | the highest `stage` of the episode     |
    | `elapsed_steps`  | `Discrete(max_steps + 1)`    | MiniGrid's `step_count`                |
    | `optimal_steps`  | `Box(0, 2**62, ())`          | fewest actions to the goal from reset  |

    Door slots follow the doors in reading order of the grid at reset (top row first, left to
    right); MiniGrid doors never move, so a slot names the same door for the whole episode (and
    for the whole run under ``per_run`` layouts). Unused slots are ``DoorState.ABSENT``, so the
    shape is the same for any MiniGrid env and layout. Together ``carrying``,
    ``carrying_color`` and ``door_state`` are the task stage: which object is in hand (colour
    decides which locked door a key opens) and which doors are open or still locked.

    ``stage`` is that progress as one number for the manager, the sub-goals reached: one per
    door open at some step since the episode's reset (a door closed again still counts), one
    more per such door that was locked (its key), and one while the agent carries a key that
    opens a door still locked. On DoorKey it is 0, 1 (key in hand), 2 (door open), the
    Key-Door-Treasure stages; on MultiRoom the doors opened; on FourRooms always 0. Dropping a
    useful key goes back to the stage before the pickup, since that is where the task then
    stands: counting every key ever held instead would leave the manager in "key in hand" with
    the key on the floor (a random walk drops it within a few steps, ``drop`` being one
    action in seven). ``progress``, the highest stage of the episode so far, never goes down:
    :class:`~torchrl_hrl.envs.gym.ProgressReward` pays its rises, so picking a dropped key up again
    pays nothing. :class:`~torchrl_hrl.envs.gym.StageEvents` turns the stage's changes into task
    events.
    ``optimal_steps`` (with ``yardstick=True``) is
    :func:`~torchrl_hrl.envs.minigrid.shortest_path.fewest_actions` at reset, the episode's
    shortest solution, for the steps ratio of the episode log.

    ## Speed

    MiniGrid renders its 7x7 view in every ``step`` and ``reset`` (``gen_obs``, about half of
    a DoorKey step), which this wrapper would discard. With ``drop_image=True`` (the default)
    the unwrapped env's ``gen_obs`` is replaced on that instance by one that skips the image,
    and its ``observation_space`` loses ``image`` to match (so gymnasium's env checkers pass);
    rendering is unaffected, but MiniGrid helpers that read the image (``agent_sees``) fail.

    Args:
        env: a MiniGrid env, possibly wrapped.
        max_doors: door slots; :meth:`reset` raises ``ValueError`` on a grid with more doors
            or more keys.
        drop_image: skip MiniGrid's image observation (see Speed).
        yardstick: write ``optimal_steps`` (a breadth-first search at every reset, a few
            milliseconds on 16x16; envs the search does not model raise at reset).
    """

    def __init__(
        self,
        env: gym.Env,
        *,
        max_doors: int = DEFAULT_MAX_DOORS,
        drop_image: bool = True,
        yardstick: bool = True,
    ) -> None:
        # recorded, so that the env's spec rebuilds it (gymnasium's check_env does)
        gym.utils.RecordConstructorArgs.__init__(
            self, max_doors=max_doors, drop_image=drop_image, yardstick=yardstick
        )
        gym.ObservationWrapper.__init__(self, env)
        base = env.unwrapped
        if not isinstance(base, MiniGridEnv):
            raise TypeError(f"expected a MiniGrid env, got {type(base).__name__}")
        if max_doors < 1:
            raise ValueError(f"max_doors must be at least 1, got {max_doors}")
        self.max_doors = max_doors
        self.observation_space = spaces.Dict(
            position=spaces.Box(
                low=np.zeros(2, dtype=np.int64),
                high=np.array([base.width - 1, base.height - 1], dtype=np.int64),
                dtype=np.int64,
            ),
            direction=spaces.Discrete(4),
            carrying=spaces.Discrete(1 + len(OBJECT_TO_IDX)),
            carrying_color=spaces.Discrete(1 + len(COLOR_TO_IDX)),
            door_state=spaces.MultiDiscrete(np.full(max_doors, len(DoorState), dtype=np.int64)),
            doors_open=spaces.Discrete(max_doors + 1),
            stage=spaces.Discrete(2 * max_doors + 1),
            progress=spaces.Discrete(2 * max_doors + 1),
            elapsed_steps=spaces.Discrete(base.max_steps + 1),
        )
        self.yardstick = yardstick
        if yardstick:
            self.observation_space["optimal_steps"] = spaces.Box(0, 2**62, (), dtype=np.int64)
        self._doors: list[Door] = []
        self._opened: set[int] = set()  # door slots open at some step of this episode
        self._locked: set[int] = set()  # door slots locked at the episode's reset
        self._progress = 0  # the highest stage of this episode
        self._optimal_steps = 0
        if drop_image:
            base.gen_obs = partial(_obs_without_image, base)
            # and says so: gymnasium's checkers (gym.make's passive one, check_env) compare the
            # env's observations with its space
            base.observation_space = spaces.Dict(
                {key: space for key, space in base.observation_space.items() if key != "image"}
            )

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        grid = self.env.unwrapped.grid
        self._doors = [cell for cell in grid.grid if isinstance(cell, Door)]
        keys = sum(isinstance(cell, Key) for cell in grid.grid)
        if max(len(self._doors), keys) > self.max_doors:
            raise ValueError(
                f"this layout has {len(self._doors)} doors and {keys} keys but "
                f"max_doors={self.max_doors}; pass a larger max_doors"
            )
        self._opened = set()
        self._locked = {slot for slot, door in enumerate(self._doors) if door.is_locked}
        self._progress = 0
        if self.yardstick:
            optimal = fewest_actions(self.env)
            if optimal is None:
                raise ValueError("this layout has no path to its goal")
            self._optimal_steps = optimal
        return self.observation(obs), info

    def observation(self, observation: Any) -> dict[str, Any]:
        base = self.env.unwrapped
        held = base.carrying
        doors = np.zeros(self.max_doors, dtype=np.int64)
        doors[: len(self._doors)] = [door_state(door) for door in self._doors]
        self._opened.update(np.flatnonzero(doors == DoorState.OPEN).tolist())
        useful_key = isinstance(held, Key) and any(
            door.is_locked and door.color == held.color for door in self._doors
        )
        stage = len(self._opened) + len(self._opened & self._locked) + useful_key
        self._progress = max(self._progress, stage)
        observation = {
            "position": np.array(base.agent_pos, dtype=np.int64),
            "direction": np.int64(base.agent_dir),
            "carrying": np.int64(0 if held is None else 1 + OBJECT_TO_IDX[held.type]),
            "carrying_color": np.int64(0 if held is None else 1 + COLOR_TO_IDX[held.color]),
            "door_state": doors,
            "doors_open": np.int64((doors == DoorState.OPEN).sum()),
            "stage": np.int64(stage),
            "progress": np.int64(self._progress),
            "elapsed_steps": np.int64(base.step_count),
        }
        if self.yardstick:
            observation["optimal_steps"] = np.array(self._optimal_steps, dtype=np.int64)
        return observation


def _reset_layout(env_id: str, seed: int, env_kwargs: dict[str, Any] | None = None) -> MiniGridEnv:
    """The unwrapped MiniGrid env of ``env_id`` reset to the layout of world ``seed``."""
    env = LayoutSeeding(
        gym.make(env_id, disable_env_checker=True, **(env_kwargs or {})),
        layout=Layout.PER_RUN,
        seed=seed,
    )
    env.reset()
    return env.unwrapped


def layout_cells(
    env_id: str, *, seed: int, env_kwargs: dict[str, Any] | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Bool ``[height, width]`` masks ``(passable, doors)`` of the layout of world ``seed`` under
    ``per_run`` (the grid of :func:`make_minigrid_gym` and of every grid of
    :func:`make_minigrid_env` with that seed):
    the cells that are not walls (doors, keys and goals included: the agent stands there in
    some stage), and the door cells. Every task of the seed's world has these (a task moves
    only the goal, never a wall)."""
    grid = _reset_layout(env_id, seed, env_kwargs).grid
    objects = [grid.get(x, y) for y in range(grid.height) for x in range(grid.width)]
    walls = torch.tensor([isinstance(obj, Wall) for obj in objects])
    doors = torch.tensor([isinstance(obj, Door) for obj in objects])
    shape = (grid.height, grid.width)
    return ~walls.view(shape), doors.view(shape)


def most_task_reward(env_id: str, *, seed: int, env_kwargs: dict[str, Any] | None = None) -> int:
    """The most task reward an episode of the layout of ``seed`` (under ``per_run``) can
    collect, as the episode log counts it (the final ``stage`` plus the goal): one per door,
    one more per locked door (its key), one for the goal. 1 on FourRooms, 3 on DoorKey; the
    same for every task of the world, whose doors tasks do not move.

        >>> from torchrl_hrl.envs.minigrid.env import most_task_reward
        >>> most_task_reward("MiniGrid-DoorKey-8x8-v0", seed=0)
        3
    """
    grid = _reset_layout(env_id, seed, env_kwargs).grid
    doors = [cell for cell in grid.grid if isinstance(cell, Door)]
    return len(doors) + sum(door.is_locked for door in doors) + 1


def task_goal(
    env_id: str, *, seed: int, task: int, env_kwargs: dict[str, Any] | None = None
) -> tuple[int, int]:
    """The goal cell ``(x, y)`` of task ``task`` of world ``seed``.

    A task of a MiniGrid world keeps what the layout seed draws first, the walls and their
    openings, and moves the goal among the world's free cells: those of the seed's layout that
    hold nothing or its goal, less the agent's start. Numbered ``i = 0, 1, ...`` in reading
    order (top row first), they are ranked by
    :func:`~torchrl_hrl.envs.kdt.dynamics.task_seed` ``(layout_seed(seed), i)``, and task ``K``'s
    goal is
    the ``K``-th of that ranking (modulo their count): the same on every machine, and distinct
    for the first tasks of a world (as many as it has free cells). The start cell and facing
    stay the world's: a task in the method's sense is what the reward asks for (here, where
    the goal is), not where episodes begin, and a fixed start leaves the goal the one thing a
    new task changes. Only the envs of :data:`TASK_ENVS` have tasks; any other ``env_id`` raises
    ``ValueError`` naming ``task`` and the id.

        >>> from torchrl_hrl.envs.minigrid.env import task_goal
        >>> task_goal("MiniGrid-FourRooms-v0", seed=0, task=0) != task_goal(
        ...     "MiniGrid-FourRooms-v0", seed=0, task=1)
        True
    """
    world = _reset_layout(env_id, seed, env_kwargs)
    if not isinstance(world, TASK_ENVS):
        names = ", ".join(cls.__name__ for cls in TASK_ENVS)
        raise ValueError(
            f"task={task}: {env_id} has no tasks (its walls and goal are drawn together); "
            f"MiniGrid envs with tasks: {names}"
        )
    grid, start = world.grid, tuple(int(v) for v in world.agent_pos)
    free = [
        (x, y)
        for y in range(grid.height)
        for x in range(grid.width)
        if (grid.get(x, y) is None or isinstance(grid.get(x, y), Goal)) and (x, y) != start
    ]
    return free[_goal_ranking(layout_seed(seed), len(free))[task % len(free)]]


@functools.cache
def _goal_ranking(minigrid_seed: int, count: int) -> tuple[int, ...]:
    """Indices ``0 .. count - 1`` ranked by ``task_seed(minigrid_seed, i)`` (see
    :func:`task_goal`; cached: every grid of a shared layout asks for the same one)."""
    return tuple(sorted(range(count), key=lambda i: task_seed(minigrid_seed, i)))


def _obs_without_image(env: MiniGridEnv) -> dict[str, Any]:
    """MiniGrid's observation less the image, for wrappers that read the state themselves."""
    return {"direction": env.agent_dir, "mission": env.mission}


class MiniGridActionSubset(gym.ActionWrapper):
    """Only some of MiniGrid's actions, renumbered ``0 .. len(actions) - 1`` in the given order.

    MiniGrid gives every task all seven actions. Some never help a task and one can undo its
    progress: ``drop`` puts DoorKey's key down wherever the agent stands, and an option's
    worker, which sees its cell and facing but not the key, cannot find it again. A subset such
    as ``("left", "right", "forward", "pickup", "toggle")`` removes that (an env setting, so a
    flat agent on the same stack gets the same actions).

    Args:
        env: a MiniGrid env, possibly wrapped.
        actions: names of :class:`minigrid.core.actions.Actions` members, each at most once.
    """

    def __init__(self, env: gym.Env, actions: Sequence[str]) -> None:
        super().__init__(env)
        names = [action.name for action in Actions]
        unknown = [name for name in actions if name not in names]
        if unknown or not actions or len(set(actions)) != len(actions):
            raise ValueError(
                f"actions must be distinct MiniGrid action names out of {names}, got "
                f"{list(actions)}"
            )
        self.actions = [Actions[name] for name in actions]
        self.action_space = spaces.Discrete(len(self.actions))

    def action(self, action: Any) -> Actions:
        return self.actions[int(action)]


def make_minigrid_gym(
    env_id: str,
    *,
    seed: int,
    layout: Layout | str = Layout.PER_RUN,
    max_doors: int = DEFAULT_MAX_DOORS,
    drop_image: bool = True,
    yardstick: bool = True,
    actions: Sequence[str] | None = None,
    task: int | None = None,
    env_kwargs: dict[str, Any] | None = None,
) -> gym.Env:
    """One MiniGrid grid with state observations and the given layout protocol, in world
    ``seed`` (see the module docstring: the grid :func:`layout_cells` describes).

    ``actions`` keeps only those MiniGrid actions (:class:`MiniGridActionSubset`; ``None``: all
    seven). ``task=K`` puts the goal at task ``K``'s cell of the world of ``seed``
    (:func:`task_goal`; it needs ``layout="per_run"`` and an env of :data:`TASK_ENVS`);
    ``None`` leaves the layout as MiniGrid draws it. ``env_kwargs`` go to ``gym.make``
    (``max_steps``, for instance). The env checker is off: it would compare the image-less
    MiniGrid observation with MiniGrid's own space.
    """
    env_kwargs = dict(env_kwargs or {})
    if task is not None:
        if layout != Layout.PER_RUN:
            raise ValueError(f"task={task} needs layout='per_run' (a task is one layout)")
        env_kwargs["goal_pos"] = task_goal(env_id, seed=seed, task=task, env_kwargs=env_kwargs)
    env = gym.make(env_id, disable_env_checker=True, **env_kwargs)
    env = LayoutSeeding(env, layout=layout, seed=seed)
    env = MiniGridStateObservation(
        env, max_doors=max_doors, drop_image=drop_image, yardstick=yardstick
    )
    return env if actions is None else MiniGridActionSubset(env, actions)


def make_minigrid_env(
    env_id: str,
    *,
    num_envs: int,
    seed: int,
    layout: Layout | str = Layout.PER_RUN,
    share_layout: bool = True,
    device: torch.device | str = "cpu",
    max_doors: int = DEFAULT_MAX_DOORS,
    yardstick: bool = True,
    actions: Sequence[str] | None = None,
    task: int | None = None,
    env_kwargs: dict[str, Any] | None = None,
) -> EnvBase:
    """``num_envs`` MiniGrid grids as one batched TorchRL env, in this process.

    The grids step in a gymnasium ``SyncVectorEnv`` with auto-reset disabled, wrapped by
    TorchRL's ``GymWrapper``: TorchRL resets the finished grids through ``_reset``, as for its
    own envs, and ``env.rollout(..., break_when_any_done=False)`` and collectors auto-reset.
    Actions and scalar observations are plain int64 indices (``categorical_action_encoding``):
    ``action``, ``direction`` etc. are ``[num_envs]``, ``position`` ``[num_envs, 2]`` and
    ``door_state`` ``[num_envs, max_doors]``; actions are MiniGrid's ``Actions`` values.
    With ``share_layout`` (the thesis's protocol, as the Key-Door-Treasure env's
    ``share_layout``) every grid is in world ``seed``, the grid of
    ``make_minigrid_gym(env_id, seed=seed)``: one abstract graph of regions for the manager to
    learn. Without it grid i is in world ``layout_seeds(seed, num_envs)[i]``. Under
    ``"per_run"`` every reset regenerates the same grid (``env.set_seed`` keeps it), under
    ``"per_episode"`` MiniGrid draws a new one each episode (shared grids then share the
    stream of layouts). ``task=K`` gives every grid task ``K`` of its world (:func:`task_goal`:
    the walls of the world, the goal moved).

        >>> from torchrl_hrl.envs.minigrid.env import make_minigrid_env
        >>> env = make_minigrid_env("MiniGrid-DoorKey-8x8-v0", num_envs=16, seed=0)
        >>> rollout = env.rollout(5, break_when_any_done=False)
        >>> rollout["position"].shape, rollout["door_state"].shape
        (torch.Size([16, 5, 2]), torch.Size([16, 5, 6]))

    Why one in-process vector env: MiniGrid steps in Python in tens of microseconds, less than
    shipping a step between processes costs. On the 2-core development machine
    (``benchmarks/minigrid_parallel.py``, 16 DoorKey-8x8 grids, random actions,
    ``env.rollout`` frames/s) this ran at 19,900 frames/s, against 5,300 for a ``SerialEnv`` of
    single-grid ``GymWrapper`` envs, 8,600 for a 2-worker ``ParallelEnv`` of 8-grid vector
    envs (3,700 of 8-grid ``SerialEnv`` s), 2,500 for an ``AsyncVectorEnv`` and 4,300 for
    TorchRL's ``GymEnv(id, num_envs=16)``. That last one also writes the reset observation
    instead of the final one into ``("next", ...)`` of a finished step, which the disabled
    auto-reset here avoids. Skipping MiniGrid's image (``drop_image``) is a 3x gain on its own.
    """
    seeds = [seed] * num_envs if share_layout else layout_seeds(seed, num_envs)
    makers = [
        partial(
            make_minigrid_gym,
            env_id,
            seed=s,
            layout=layout,
            max_doors=max_doors,
            yardstick=yardstick,
            actions=actions,
            task=task,
            env_kwargs=env_kwargs,
        )
        for s in seeds
    ]
    return batched_gym_env(makers, device=device)
