"""The hierarchical policy: the manager picks options, the worker actor acts within them."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import TensorDictSequential
from torchrl.data import Composite, Unbounded
from torchrl.envs import TensorDictPrimer
from torchrl.modules import ProbabilisticActor

from torchrl_hrl.options.manager import OptionStateKeys, TabularManager


def option_state_primer(
    batch_size: Sequence[int], keys: OptionStateKeys | None = None
) -> TensorDictPrimer:
    """The :class:`~torchrl.envs.TensorDictPrimer` declaring the option state a policy carries.

    ``option``, ``option_start_region``, ``option_start_stage`` and ``option_steps`` (int64) and
    ``option_return`` (float32), all of shape ``batch_size``, zero at reset: ``step_mdp`` then
    carries them from one step (and one collector batch) to the next. ``keys`` renames them
    (pass the manager's ``tensor_keys`` after ``manager.set_keys``).
    """
    keys = OptionStateKeys() if keys is None else keys
    batch_size = torch.Size(batch_size)
    dtypes = {key: torch.long for key in keys.names()}
    dtypes[keys.option_return] = torch.float32
    specs = {key: Unbounded(shape=batch_size, dtype=dtype) for key, dtype in dtypes.items()}
    return TensorDictPrimer(Composite(specs, shape=batch_size))


class HierarchicalPolicy(TensorDictSequential):
    """``TensorDictSequential(manager, actor)``: one TorchRL policy for the whole hierarchy.

    The env must carry the option state (:meth:`primer`) and end options
    (:class:`~torchrl_hrl.options.OptionTermination`); both are stateless, so the env side can
    live in sub-processes. The policy runs unchanged in a
    :class:`~torchrl.collectors.Collector`, which calls this very object (in-place updates of
    the registry, the Q-table and the workers apply at once), and in multi-process collectors,
    where the registry, the Q-table and the manager's episode counter are buffers that travel
    with the weights: torchrl's default shared-memory sync lets the workers read them in place;
    with ``SharedMemWeightSyncScheme(atomic=True)`` call ``collector.update_policy_weights_()``
    after each round of updates. Build the workers of such a policy with whole storage
    (``WorkerConfig()``, ``option_storage="auto"``). Options are discovered on the learner,
    from the collected batches (:class:`~torchrl_hrl.options.OptionDiscovery`).

    Args:
        manager (TabularManager): chooses ``option`` where the previous one ended.
        actor (ProbabilisticActor): the worker policy, reading its input keys (``local_cell`` by
            default) and ``option``.

    Examples:
        >>> import torch
        >>> from torchrl.collectors import Collector
        >>> from torchrl.envs import Compose, InitTracker, TransformedEnv
        >>> from torchrl_hrl import KeyDoorTreasureEnv, RegionCompression
        >>> from torchrl_hrl.options import (HierarchicalPolicy, OptionDiscovery,
        ...     OptionRegistry, OptionTermination, OptionWorkers, TabularManager, WorkerConfig)
        >>> compression = RegionCompression(size=8, region_size=4)
        >>> registry = OptionRegistry(num_regions=compression.num_regions, capacity=64)
        >>> workers = OptionWorkers(registry, WorkerConfig(architecture="multihead"),
        ...     num_cells=compression.cells_per_region, num_actions=4)
        >>> policy = HierarchicalPolicy(TabularManager(registry), workers.actor)
        >>> discovery = OptionDiscovery(registry)
        >>> env = TransformedEnv(  # one manager: every grid on one layout
        ...     KeyDoorTreasureEnv(size=8, batch_size=(64,), share_layout=True, seed=0),
        ...     Compose(compression, InitTracker(), policy.primer(batch_size=(64,)),
        ...             OptionTermination()))
        >>> collector = Collector(env, policy, frames_per_batch=64 * 20, total_frames=64 * 40)
        >>> for batch in collector:
        ...     batch = discovery(batch)
        ...     td_errors = policy.manager.update(**policy.manager.completed_options(batch))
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

    def primer(self, batch_size: Sequence[int]) -> TensorDictPrimer:
        """The option state this policy's manager reads (:func:`option_state_primer`)."""
        return option_state_primer(batch_size, self.manager.tensor_keys)
