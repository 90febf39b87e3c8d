"""A transform numbering the grids of every collector worker, for asynchronous batches."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import Composite, Unbounded
from torchrl.envs import Transform

from torchrl_hrl import keys


class EnvRowIndex(Transform):
    """Writes ``env_row`` int64 ``[B]``: the global index of each grid over all collector
    workers (``first_row + b``), so batches of an asynchronous collector, which come from one
    worker at a time, can be matched to their rows."""

    def __init__(self, first_row: int) -> None:
        super().__init__(in_keys=[], out_keys=[keys.ENV_ROW])
        self.first_row = first_row

    def _rows(self, tensordict: TensorDictBase) -> torch.Tensor:
        (rows,) = tensordict.batch_size
        return torch.arange(self.first_row, self.first_row + rows, device=tensordict.device)

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return next_tensordict.set(keys.ENV_ROW, self._rows(next_tensordict))

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        observation_spec[keys.ENV_ROW] = Unbounded(
            shape=observation_spec.shape, dtype=torch.long, device=observation_spec.device
        )
        return observation_spec
