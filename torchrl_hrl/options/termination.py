"""The env-side transform running the options' clock: when an option ends, and its return."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Binary, Composite
from torchrl.envs import Transform

from torchrl_hrl import keys
from torchrl_hrl.keys import SetKeysMixin
from torchrl_hrl.options.manager import OptionStateKeys


class OptionTermination(SetKeysMixin, Transform):
    """Ends options and advances the option state in ``"next"`` on every env step.

    It is stateless: it reads the running option's state at the root (written by the manager)
    and the step's outcome in ``"next"`` (``region``, ``event``, ``reward``, ``done``,
    ``terminated``), and holds no reference to the option registry, so it runs unchanged inside
    ``ParallelEnv`` sub-envs and multi-process collector workers. Discovering options and the
    worker reward need the registry and happen on the learner
    (:class:`~torchrl_hrl.options.OptionDiscovery`, :class:`~torchrl_hrl.options.WorkerReward`).
    It writes in ``"next"``:

    - ``option``, ``option_start_region``, ``option_start_stage``: copied from the root;
    - ``option_steps``: one more; ``option_return``: plus ``gamma ** option_steps * reward``;
    - ``option_end`` ``[*B, 1]``: the region changed, a task event happened, the option ran
      ``max_steps`` steps or the episode ended;
    - ``option_terminated`` ``[*B, 1]``: the option ended by its outcome (region change, event)
      or at the goal, i.e. not by its step limit or an env truncation alone: no bootstrap.

    On reset it writes ``option_end=True`` (no option is running) and
    ``option_terminated=False``. Append it after the compression and the policy's primer.

    Keyword Args:
        max_steps (int): step limit of an option. Defaults to 6 (thesis).
        gamma (float): the manager's discount used in ``option_return``. Defaults to 0.9.

    Examples:
        >>> from torchrl.envs import Compose, InitTracker, TransformedEnv
        >>> from torchrl_hrl import KeyDoorTreasureEnv, RegionCompression
        >>> from torchrl_hrl.options import OptionTermination, option_state_primer
        >>> env = TransformedEnv(KeyDoorTreasureEnv(size=8, batch_size=(2,)), Compose(
        ...     RegionCompression(size=8, region_size=4), InitTracker(),
        ...     option_state_primer(batch_size=(2,)), OptionTermination()))
        >>> env.rand_step(env.reset())["next", "option_steps"]
        tensor([1, 1])
    """

    @dataclass
    class _AcceptedKeys(OptionStateKeys):
        """Keys read and written by :class:`OptionTermination` (change with ``set_keys``): the
        option state of :class:`~torchrl_hrl.options.manager.OptionStateKeys`, the inputs
        ``region``, ``event``, ``reward``, ``done``, ``terminated`` and the outputs
        ``option_end``, ``option_terminated``."""

        region: NestedKey = keys.REGION
        event: NestedKey = keys.EVENT
        reward: NestedKey = keys.REWARD
        done: NestedKey = keys.DONE
        terminated: NestedKey = keys.TERMINATED
        option_end: NestedKey = keys.OPTION_END
        option_terminated: NestedKey = keys.OPTION_TERMINATED

    def __init__(self, *, max_steps: int = 6, gamma: float = 0.9) -> None:
        if max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {max_steps}.")
        if not 0.0 <= gamma <= 1.0:
            raise ValueError(f"gamma must lie in [0, 1], got {gamma}.")
        super().__init__()
        self.max_steps = max_steps
        self.gamma = gamma
        self._keys_changed()

    def _keys_changed(self) -> None:
        k = self.tensor_keys
        state = k.names()
        self.in_keys = [k.region, k.event, *state]
        self.out_keys = [*state, k.option_end, k.option_terminated]

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        k = self.tensor_keys
        region, next_region = tensordict.get(k.region), next_tensordict.get(k.region)
        event = next_tensordict.get(k.event)
        steps = tensordict.get(k.option_steps)
        reward = next_tensordict.get(k.reward).squeeze(-1)
        terminated = next_tensordict.get(k.terminated).squeeze(-1)
        done = next_tensordict.get(k.done).squeeze(-1)

        by_outcome = (next_region != region) | (event > 0) | terminated
        ended = by_outcome | done | (steps + 1 >= self.max_steps)

        for key in (k.option, k.option_start_region, k.option_start_stage):
            next_tensordict.set(key, tensordict.get(key))
        next_tensordict.set(k.option_steps, steps + 1)
        next_tensordict.set(
            k.option_return, tensordict.get(k.option_return) + self.gamma**steps * reward
        )
        next_tensordict.set(k.option_end, ended.unsqueeze(-1))
        next_tensordict.set(k.option_terminated, by_outcome.unsqueeze(-1))
        return next_tensordict

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        k = self.tensor_keys
        shape = (*tensordict_reset.batch_size, 1)
        device = tensordict_reset.device
        tensordict_reset.set(k.option_end, torch.ones(shape, dtype=torch.bool, device=device))
        tensordict_reset.set(
            k.option_terminated, torch.zeros(shape, dtype=torch.bool, device=device)
        )
        return tensordict_reset

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Applies the step logic to a stored transition ``tensordict`` (root and ``"next"``)."""
        self._step(tensordict, tensordict.get("next"))
        return tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        k = self.tensor_keys
        shape = (*observation_spec.shape, 1)
        device = observation_spec.device
        observation_spec[k.option_end] = Binary(shape=shape, dtype=torch.bool, device=device)
        observation_spec[k.option_terminated] = Binary(shape=shape, dtype=torch.bool, device=device)
        return observation_spec
