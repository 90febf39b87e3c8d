"""The hierarchical policy: the manager picks options, the worker actor acts within them."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import TensorDictSequential
from torchrl.data import Composite, Unbounded
from torchrl.envs import TensorDictPrimer
from torchrl.modules import ProbabilisticActor

from torchrl_hrl.modules.manager import OPTION_STATE_KEYS, TabularManager


def option_state_primer(batch_size: Sequence[int]) -> TensorDictPrimer:
    """The :class:`~torchrl.envs.TensorDictPrimer` declaring the option state a policy carries.

    ``option``, ``option_start_region``, ``option_start_stage`` and ``option_steps`` (int64) and
    ``option_return`` (float32), all of shape ``batch_size``, zero at reset: ``step_mdp`` then
    carries them from one step (and one collector batch) to the next.
    """
    batch_size = torch.Size(batch_size)
    dtypes = {key: torch.long for key in OPTION_STATE_KEYS} | {"option_return": torch.float32}
    specs = {key: Unbounded(shape=batch_size, dtype=dtype) for key, dtype in dtypes.items()}
    return TensorDictPrimer(Composite(specs, shape=batch_size))


class HierarchicalPolicy(TensorDictSequential):
    """``TensorDictSequential(manager, actor)``: one TorchRL policy for the whole hierarchy.

    The env must carry the option state (:meth:`primer`) and end options
    (:class:`~torchrl_hrl.modules.OptionTermination`); then the policy runs unchanged in a
    :class:`~torchrl.collectors.Collector`, which calls this very object, so in-place updates
    of the manager's Q-table and of the workers' parameters apply at once.

    Args:
        manager (TabularManager): chooses ``option`` where the previous one ended.
        actor (ProbabilisticActor): the worker policy, reading ``local_cell`` and ``option``.

    Examples:
        >>> import torch
        >>> from torchrl.collectors import Collector
        >>> from torchrl.envs import Compose, InitTracker, TransformedEnv
        >>> from torchrl_hrl.envs import KeyDoorTreasureEnv, RegionCompression
        >>> from torchrl_hrl.modules import (OptionRegistry, OptionTermination, OptionWorkers,
        ...     completed_options,
        ...     TabularManager, WorkerConfig)
        >>> compression = RegionCompression(size=8, region_size=4)
        >>> registry = OptionRegistry(num_regions=compression.num_regions, capacity=64)
        >>> workers = OptionWorkers(registry, WorkerConfig(architecture="multihead"),
        ...     num_cells=compression.cells_per_region, num_actions=4)
        >>> policy = HierarchicalPolicy(TabularManager(registry), workers.actor)
        >>> env = TransformedEnv(KeyDoorTreasureEnv(size=8, batch_size=(64,), seed=0), Compose(
        ...     compression, InitTracker(), policy.primer(batch_size=(64,)),
        ...     OptionTermination(registry)))
        >>> collector = Collector(env, policy, frames_per_batch=64 * 20, total_frames=64 * 40)
        >>> for batch in collector:
        ...     td_errors = policy.manager.update(**completed_options(batch))
        >>> collector.shutdown()
        >>> registry.num_options > 4
        True
    """

    def __init__(self, manager: TabularManager, actor: ProbabilisticActor) -> None:
        super().__init__(manager, actor)

    @property
    def manager(self) -> TabularManager:
        return self.module[0]

    @property
    def actor(self) -> ProbabilisticActor:
        return self.module[1]

    @staticmethod
    def primer(batch_size: Sequence[int]) -> TensorDictPrimer:
        """See :func:`option_state_primer`."""
        return option_state_primer(batch_size)
