"""Key-Door-Treasure as a TorchRL environment: ``B`` grids in one tensor env, or one unbatched."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from torchrl_hrl import keys
from torchrl_hrl.envs.kdt.codes import Stage, TaskEvent
from torchrl_hrl.envs.kdt.dynamics import KeyDoorTreasureConfig, KeyDoorTreasureDynamics
from torchrl_hrl.envs.kdt.maps import GridMap
from torchrl_hrl.envs.kdt.rendering import render_ascii, render_rgb


class KeyDoorTreasureEnv(EnvBase):
    """Key-Door-Treasure gridworld (MiniGrid DoorKey semantics), ``B`` grids stepped at once.

    **Description**

    A square grid of side ``size`` (outer wall ring included). An inner wall column splits it
    into two rooms and holds one locked door. The key and the agent start in the left room; the
    treasure (goal) is in the right room: the bottom-right interior cell, unless a ``task`` is
    given (see **Tasks**). The agent must pick up the key, open the door and reach the goal.
    Every grid of the batch is advanced by the same tensor operations (no Python loop over
    grids) on any torch device. ``batch_size=()`` gives one unbatched grid.

    **Action Space**

    ``Categorical(4)``, or ``Categorical(6)`` with ``interaction="explicit"``; the values are
    :class:`~torchrl_hrl.envs.kdt.codes.Action`. With probability ``slip`` (0.2) the executed action
    is drawn uniformly from the action set. ``action`` may be a tensor of any integer dtype;
    :meth:`step` raises ``TypeError`` for a floating point, bool or complex one (even ``1.0``)
    and ``ValueError`` for a value outside ``[0, 4)`` (``[0, 6)`` explicit), naming the values
    and grids.

    ===  ======  ===================================================================
    Num  Name    Action
    ===  ======  ===================================================================
    0    NORTH   move to ``(x, y - 1)``
    1    EAST    move to ``(x + 1, y)``
    2    SOUTH   move to ``(x, y + 1)``
    3    WEST    move to ``(x - 1, y)``
    4    PICKUP  explicit only: pick up the key in a 4-adjacent cell
    5    TOGGLE  explicit only: open the locked door in a 4-adjacent cell, key held
    ===  ======  ===================================================================

    **Observation**

    Shapes for ``batch_size=(B,)``; with ``batch_size=()`` the leading ``B`` is absent. No image
    is computed unless :meth:`render` is called.

    =================  =====  ==========  =======================================================
    key                dtype  shape       meaning
    =================  =====  ==========  =======================================================
    ``position``       int64  ``[B, 2]``  agent cell ``(x, y)``, ``(0, 0)`` the top-left wall
    ``has_key``        bool   ``[B]``     the key is carried
    ``door_open``      bool   ``[B]``     the door is open
    ``stage``          int64  ``[B]``     :class:`~torchrl_hrl.envs.kdt.codes.Stage`: 0 need key,
                                          1 need door, 2 door open
    ``elapsed_steps``  int64  ``[B]``     steps taken in the current episode (not
                                          ``step_count``, which torchrl's ``StepCounter`` writes)
    ``event``          int64  ``[B]``     :class:`~torchrl_hrl.envs.kdt.codes.TaskEvent` of the last
                                          step: 0 none, 1 key, 2 door, 3 goal
    ``optimal_steps``  int64  ``[B]``     fewest actions that solve the episode from its start (a
                                          per-layout breadth-first search table, slip ignored)
    ``world``          int64  ``[B]``     digest of the grid's layout (``layout="per_run"``; 0
                                          under ``per_episode``): equal for grids of one world
    =================  =====  ==========  =======================================================

    **World and stream**

    The layout comes from the ``world`` (an int, 0 by default): walls, door, key, goal, and the
    start cell with ``fixed_start``, drawn once at construction, the same on every device and
    for every grid (``share_layout=False``: a layout per grid, all drawn from the world). The
    *stream* is everything else random: slips, the start cell of every episode, and under
    ``layout="per_episode"`` the layouts. ``seed`` seeds the stream; TorchRL's
    :meth:`set_seed` reseeds it and only it (from the next draw on: the next reset's start,
    the next slip), so ``ParallelEnv``, ``SerialEnv`` and multi-process collectors, which seed
    sub-envs and workers ``s, s + 1, ...``, give them their own streams in one world. Give
    each worker of your own loop its own ``seed`` and the same ``world``. The ``world``
    observation lets the learner check that every grid it learns from is in one world
    (:class:`~torchrl_hrl.options.OptionDiscovery` refuses a batch of two). Building the world
    advances the stream by a few draws (the ones a single generator once spent on the layout),
    so ``world=s, seed=s`` replays the episodes the env gave before world and stream were apart.

    **Rewards**

    +1 on picking up the key, +1 on opening the door, +1 on reaching the goal (episode return at
    most 3); minus ``bump_penalty`` (default 0) for a blocked move. ``reward`` is float32
    ``[B, 1]``.

    **Termination**

    ``terminated`` when the goal is reached; ``truncated`` after ``max_steps`` (300) steps
    (``done``, ``terminated``, ``truncated`` bool ``[B, 1]``). Grids are reset independently
    through the ``"_reset"`` mask. A grid whose episode ended must be reset before it is stepped
    again: :meth:`step` raises ``RuntimeError`` naming the grids (and the step their episode
    ended at) otherwise. ``rollout`` with ``break_when_any_done=False``, ``step_and_maybe_reset``
    and TorchRL collectors reset done grids before their next step, so they never see it.

    **Tasks**

    A *world* and a sequence of *tasks* in it, for transfer experiments (16x16 maps whose tasks
    keep the walls and move key, door and treasure, as in Steccanella et al. 2020). ``task=None``
    (the default) draws the world's one layout with the goal at ``(size - 2, size - 2)``;
    ``task=K`` (an int ``>= 0``) draws task ``K`` of the world:

    ============  ===========================================  =====================================
    part          task ``K`` of world ``w``                    drawn from
    ============  ===========================================  =====================================
    wall column   the same for every ``K`` (the world)         a CPU ``torch.Generator`` seeded with
                                                               ``w``: its first draw, the column
                                                               ``task=None`` draws for ``w``
    door row      any interior row ``[1, size - 2]``; task     a CPU ``torch.Generator`` seeded with
                  0's for every ``K`` with ``keep_door``       ``task_seed(w, K)``, in this order:
                                                               door row, key cell, goal cell, and
                                                               the start cell of ``fixed_start``
    key cell      left room ``x < wall_col``                   (same)
    goal cell     right room ``x > wall_col``                  (same)
    start cell    left room, not the key; per episode unless   the stream, as with ``task=None``
                  ``fixed_start``
    ============  ===========================================  =====================================

    :func:`~torchrl_hrl.envs.kdt.dynamics.task_seed` ``(w, K)`` is the first ``uint64`` of
    ``numpy.random.SeedSequence(w, spawn_key=(K,))``, so task ``K`` of a world is the same on
    every machine, device and run, and tasks ``0, 1, 2, ...`` of one world share the wall column
    (with ``keep_door=True`` the whole wall, door included: only key and goal move). Tasks need
    ``layout="per_run"``; with ``share_layout=False`` every grid of the batch has its own layout.
    The goal is held per grid in ``dynamics.goal_x, goal_y`` (saved in ``state_dict``) and read
    by the rules, ``optimal_steps`` and :meth:`render`. Transfer: build one env per task with
    the same ``world`` and ``task=0, 1, 2, ...``.

    **Maps**

    ``map=`` gives every grid a layout typed in ASCII (:mod:`~torchrl_hrl.envs.kdt.maps`), any
    rectangle, one character per cell: ``#`` wall (the border is walls), ``.`` floor, ``S`` a
    cell an episode may start on (one or more; each episode starts on one, uniformly, from the
    stream), ``K`` the key, ``D`` the locked door, ``G`` the treasure (one of each). The rules,
    the slip, the rewards and the ``optimal_steps`` yardstick are the drawn layouts' (the door
    is opened from any floor cell next to it on the key's side). A map that breaks the legend
    or cannot be played (a start that cannot reach the key, a treasure reached without the
    door, ...) is refused with a one-line ``ValueError`` naming the map and the problem, with
    its row and column. A drawn layout written as a map
    (:func:`~torchrl_hrl.envs.kdt.rendering.layout_map`: its left room's floor ``S``) plays
    the same episodes for the same ``seed``: the stream makes the same draws.

    **Registered Configurations**

    Gymnasium, single grid (see :mod:`torchrl_hrl.envs.kdt.gym`):

    - ``torchrl_hrl/KeyDoorTreasure-8x8-v0``
    - ``torchrl_hrl/KeyDoorTreasure-16x16-v0``
    - ``torchrl_hrl/KeyDoorTreasure-v0`` (takes ``size=``)

    Every id takes the keyword arguments of
    :class:`~torchrl_hrl.envs.kdt.dynamics.KeyDoorTreasureConfig`, ``task`` and ``keep_door``
    included.

    **Differences from MiniGrid DoorKey**

    No agent direction and no partial view: four absolute moves instead of turn/forward. The key
    is picked up and the door opened on contact (walking onto the key; walking into the locked
    door with the key opens it and the agent stays put) unless ``interaction="explicit"``.
    Rewards are +1 per sub-goal, not a single time-discounted reward at the goal. Actions slip
    with probability 0.2. The layout is the world's (``layout="per_run"``) unless
    ``layout="per_episode"``.

    Args:
        size: grid side, walls included, >= 5.
        batch_size: ``()`` (one unbatched grid) or ``(B,)`` (``B`` grids); an int means ``(B,)``.
        slip, max_steps, interaction, layout, share_layout, fixed_start, bump_penalty: see
            :class:`~torchrl_hrl.envs.kdt.dynamics.KeyDoorTreasureConfig`.
        task: ``None`` or the task index ``K >= 0`` (see **Tasks**); a negative or non-integer
            task, or a task with ``layout="per_episode"``, raises ``ValueError``.
        keep_door: with a ``task``, keep task 0's door row (only key and goal move).
        world: the seed of the layout (see **World and stream**); ``None``: world 0 under
            ``layout="per_run"`` (``per_episode`` draws its layouts from the stream and takes
            none, and a map is its own world).
        map: a layout typed in ASCII in place of a drawn one (see **Maps**): a
            :class:`~torchrl_hrl.envs.kdt.maps.GridMap` or the path of its file; ``size`` is
            then the map's.
        device: torch device of all tensors.
        seed: seed of the stream (slips, starts; ``per_episode`` layouts), a worker's own;
            random when ``None``.

    Examples:
        >>> from torchrl.envs.utils import check_env_specs
        >>> from torchrl_hrl.envs.kdt import KeyDoorTreasureEnv
        >>> env = KeyDoorTreasureEnv(size=8, batch_size=(256,), seed=0)
        >>> check_env_specs(env)
        >>> rollout = env.rollout(10)
        >>> rollout["next", "position"].shape
        torch.Size([256, 10, 2])
        >>> print(env.render())  # doctest: +SKIP

        One unbatched grid (``batch_size=()``), driven with a named action:

        >>> import torch
        >>> from torchrl_hrl.envs.kdt import Action, KeyDoorTreasureEnv, Stage
        >>> env = KeyDoorTreasureEnv(size=8, batch_size=(), slip=0.0, seed=0)
        >>> td = env.reset()
        >>> td["position"].shape, bool(td["stage"] == Stage.NEED_KEY)
        (torch.Size([2]), True)
        >>> td["action"] = torch.tensor(Action.SOUTH)
        >>> nxt = env.step(td)["next"]
        >>> nxt["elapsed_steps"], nxt["reward"].shape
        (tensor(1), torch.Size([1]))

        Two workers' envs: one world, each its own stream of slips and starts:

        >>> workers = [KeyDoorTreasureEnv(size=8, batch_size=(4,), world=3, seed=s) for s in (0, 1)]
        >>> bool((workers[0].reset()["world"] == workers[1].reset()["world"]).all())
        True

        Tasks 0 and 1 of one world: same wall column, key and goal moved:

        >>> first = KeyDoorTreasureEnv(size=16, world=0, task=0).dynamics
        >>> second = KeyDoorTreasureEnv(size=16, world=0, task=1).dynamics
        >>> bool(first.wall_col == second.wall_col)
        True
        >>> bool((first.goal_x > first.wall_col).all())
        True
    """

    _supports_set_state = False

    def __init__(
        self,
        size: int = 8,
        batch_size: Sequence[int] | torch.Size | int = (1,),
        *,
        slip: float = 0.2,
        max_steps: int = 300,
        interaction: str = "contact",
        layout: str = "per_run",
        share_layout: bool = True,
        fixed_start: bool = False,
        bump_penalty: float = 0.0,
        task: int | None = None,
        keep_door: bool = False,
        world: int | None = None,
        map: GridMap | str | Path | None = None,
        device: torch.device | str | None = None,
        seed: int | None = None,
    ) -> None:
        batch_size = torch.Size([batch_size] if isinstance(batch_size, int) else batch_size)
        if len(batch_size) > 1 or (batch_size and batch_size[0] < 1):
            raise ValueError(f"batch_size must be () or (B,) with B >= 1, got {tuple(batch_size)}")
        if isinstance(map, (str, Path)):
            map = GridMap.load(map)
        self.config = KeyDoorTreasureConfig(
            size=size,
            slip=slip,
            max_steps=max_steps,
            interaction=interaction,
            layout=layout,
            share_layout=share_layout,
            fixed_start=fixed_start,
            bump_penalty=bump_penalty,
            task=task,
            keep_door=keep_door,
            map=map,
        )
        if world is not None and map is not None:
            raise ValueError(
                f"world={world!r}: {map.source} is the world (a map is one layout), so world "
                "must be None"
            )
        if world is not None and layout != "per_run":
            raise ValueError(
                f"world={world!r} names a layout='per_run' world; layout={layout!r} draws every "
                "episode's layout from the stream (seed), so world must be None"
            )
        super().__init__(device=device, batch_size=batch_size)
        # an unbatched env steps one grid and drops its batch dimension at the boundary
        num_grids = batch_size.numel()
        self.dynamics = KeyDoorTreasureDynamics(
            self.config, num_grids, device=self.device, world=world or 0, seed=seed
        )
        self._make_specs()

    @classmethod
    def side_by_side(cls, envs: Sequence[KeyDoorTreasureEnv]) -> KeyDoorTreasureEnv:
        """One env holding the grids of ``envs`` in order (each built with the same settings
        and one batch dim), every grid with its env's layout and running episode: the worlds of
        several runs stepped in one call (a batched seed group). The stream of slips and starts
        is the first env's from here on, for every grid."""
        first = envs[0]
        for index, env in enumerate(envs):
            if env.config != first.config or env.batch_size != first.batch_size:
                raise ValueError(
                    f"env {index} differs from env 0 in its settings or its batch "
                    f"{tuple(env.batch_size)}: side by side, every env has env 0's."
                )
        cfg = first.config
        together = cls(
            size=cfg.size,
            batch_size=(len(envs) * first.batch_size.numel(),),
            slip=cfg.slip,
            max_steps=cfg.max_steps,
            interaction=cfg.interaction,
            layout=cfg.layout,
            share_layout=cfg.share_layout,
            fixed_start=cfg.fixed_start,
            bump_penalty=cfg.bump_penalty,
            task=cfg.task,
            keep_door=cfg.keep_door,
            map=cfg.map,
            device=first.device,
        )
        states = [env.running_state() for env in envs]
        joined = {
            name: torch.cat([state[name] for state in states])
            for name in KeyDoorTreasureDynamics.STATE_TENSORS
        }
        together.load_running_state(joined | {"generator": states[0]["generator"]})
        return together

    def _make_specs(self) -> None:
        shape, dev = self.batch_size, self.device
        width, height = self.config.width, self.config.height
        flag = Categorical(2, shape=shape, dtype=torch.bool, device=dev)
        corner = torch.tensor([width - 1, height - 1], device=dev).expand(*shape, 2)
        self.observation_spec = Composite(
            position=Bounded(0, corner, shape=(*shape, 2), dtype=torch.long, device=dev),
            has_key=flag,
            door_open=flag.clone(),
            stage=Categorical(len(Stage), shape=shape, dtype=torch.long, device=dev),
            elapsed_steps=Bounded(
                0, self.config.max_steps, shape=shape, dtype=torch.long, device=dev
            ),
            event=Categorical(len(TaskEvent), shape=shape, dtype=torch.long, device=dev),
            optimal_steps=Bounded(
                0, max(width, height) ** 3, shape=shape, dtype=torch.long, device=dev
            ),
            world=Unbounded(shape=shape, dtype=torch.long, device=dev),
            shape=shape,
            device=dev,
        )
        self.action_spec = Categorical(self.config.num_actions, shape=shape, device=dev)
        self.reward_spec = Unbounded(shape=(*shape, 1), dtype=torch.float32, device=dev)
        done = Categorical(2, shape=(*shape, 1), dtype=torch.bool, device=dev)
        self.done_spec = Composite(
            done=done, terminated=done.clone(), truncated=done.clone(), shape=shape, device=dev
        )

    def _observation(self) -> dict[str, torch.Tensor]:
        """The dynamics' observation tensors, shaped ``[num_grids, ...]``."""
        dyn = self.dynamics
        return {
            "position": dyn.position,
            "has_key": dyn.has_key.clone(),
            "door_open": dyn.door_open.clone(),
            "stage": dyn.stage,
            "elapsed_steps": dyn.step_count.clone(),
            "event": dyn.event.clone(),
            "optimal_steps": dyn.optimal_steps(),
            keys.WORLD: dyn.world_id.clone(),
        }

    def _to_env(self, entries: dict[str, torch.Tensor]) -> TensorDictBase:
        """Entries shaped ``[num_grids, ...]`` as a TensorDict of the env's batch size."""
        td = TensorDict(entries, batch_size=(self.dynamics.num_grids,), device=self.device)
        return td.reshape(self.batch_size)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        n = self.dynamics.num_grids
        mask = None if tensordict is None else tensordict.get("_reset", None)
        if mask is None:
            mask = torch.ones(n, dtype=torch.bool, device=self.device)
        else:
            mask = mask.reshape(n)
        self.dynamics.reset(mask)
        done = torch.zeros((n, 1), dtype=torch.bool, device=self.device)
        return self._to_env(
            {
                **self._observation(),
                "done": done,
                "terminated": done.clone(),
                "truncated": done.clone(),
            }
        )

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action").reshape(self.dynamics.num_grids)
        self.dynamics.check_step(action)
        reward, terminated, truncated = self.dynamics.step(action)
        terminated, truncated = terminated.unsqueeze(-1), truncated.unsqueeze(-1)
        return self._to_env(
            {
                **self._observation(),
                "reward": reward.unsqueeze(-1),
                "done": terminated | truncated,
                "terminated": terminated,
                "truncated": truncated,
            }
        )

    def _set_seed(self, seed: int | None) -> None:
        """TorchRL's ``set_seed``: the stream only (see **World and stream**)."""
        self.dynamics.seed_stream(seed)

    @property
    def world(self) -> int:
        """The world's seed (``layout="per_run"``; see **World and stream**)."""
        return self.dynamics.world

    def passable_cells(self) -> torch.Tensor:
        """Bool ``[grids, size, size]``, ``[grid, y, x]``: the cells that are not walls (the door
        counted open), which :class:`~torchrl_hrl.compression.ConnectedRegionCompression` cuts
        its blocks along."""
        return ~self.dynamics.wall_grid()

    def running_state(self) -> dict[str, torch.Tensor]:
        """Everything needed to continue the running episodes exactly: the grids' tensors and
        the random stream (:meth:`load_running_state` restores it). A collector's own
        ``state_dict`` holds no state of its env's episodes."""
        return self.dynamics.state_dict()

    def load_running_state(self, state: dict[str, torch.Tensor]) -> None:
        """Continue from :meth:`running_state`'s output."""
        self.dynamics.load_state_dict(state)

    def optimal_steps(self) -> torch.Tensor:
        """Fewest actions start -> key -> door -> goal for each grid's layout and episode start.

        Shaped like the env's batch (``[B]``, or ``[]`` when unbatched).
        """
        return self.dynamics.optimal_steps().reshape(self.batch_size)

    def render(self, index: int = 0, mode: str = "ascii", tile: int = 16) -> str | np.ndarray:
        """Picture of grid ``index``: ``mode="ascii"`` (str) or ``"rgb_array"`` (uint8 HxWx3)."""
        if mode == "ascii":
            return render_ascii(self.dynamics, index)
        if mode == "rgb_array":
            return render_rgb(self.dynamics, index, tile)
        raise ValueError(f"mode must be one of ('ascii', 'rgb_array'), got {mode!r}")
