"""Option policies and values: separate networks per option, or a shared trunk with heads.

Both architectures of the thesis are one :class:`OptionNetwork`: a trunk followed by a head, each
a :class:`~torchrl_hrl.options.stacked.StackedMLP` of fixed capacity. The head is always
indexed by option id; the trunk by option id (``separate``), by the option's start region
(``multihead``, ``trunk_sharing="region"``) or by nothing (``multihead``, ``"global"``).
Policy and value are separate networks, each with its own trunk, as in the thesis's §3.3 count.

Two encoders feed the trunk (``WorkerConfig.encoder``). ``"one_hot"`` reads the local cell,
optionally with the task stage, as one-hot positions, so an option's network is a function of a
few dozen input values. A large batch (a replay sample, an A2C batch) is then evaluated as a
table: each option once on every input value, by batched matrix products, then one gather of the
batch's rows. The table spans the registered options past the exploration ones (ids
``num_regions .. n-1``, views of the weights; exploration rows are zeros) or, when that is too
many, the batch's distinct options; a small batch (one collector step) is evaluated row by row.
All ways give the same outputs and gradients. ``"mlp"`` reads any observation keys
(``WorkerConfig.input_keys``) as one dense float vector; its inputs take too many values for a
table, so every batch goes row by row.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torch import Tensor, nn
from torchrl.modules import ProbabilisticActor, ValueOperator

from torchrl_hrl import keys
from torchrl_hrl.keys import SetKeysMixin
from torchrl_hrl.options.registry import EXPLORATION, OptionRegistry
from torchrl_hrl.options.stacked import StackedMLP

ARCHITECTURES = ("separate", "multihead")
TRUNK_SHARINGS = ("region", "global")
TABLE_EVALUATIONS = ("auto", "registered", "distinct", "rows")
ENCODERS = ("one_hot", "mlp")
OPTION_STORAGES = ("auto", "on_demand", "full")
# Options' layers are added this many at a time: each growth copies the stacks and the
# optimiser's moments, so a run grows a handful of times (a 32x32 grid's ~110 trained options
# fill 4 blocks), and fewer than this many stored layers wait unused. A block of 32 layers also
# ends on a whole CPU vector, where fused Adam rounds as it does over the whole allocation.
OPTION_BLOCK = 32


@dataclass
class WorkerConfig:
    """Shape of the worker networks.

    Attributes:
        architecture (str): ``"separate"`` (one MLP per option) or ``"multihead"`` (shared trunk,
            one head per option).
        hidden (int): width of every hidden layer.
        trunk_layers (int): hidden layers of the trunk.
        head_layers (int): layers of a head; 1 is a linear head (the thesis's count), each extra
            layer adds a hidden layer of width ``hidden`` to every head.
        trunk_sharing (str): ``"region"`` (one trunk per start region) or ``"global"`` (one
            trunk); only read by ``multihead``.
        use_stage (bool): append the one-hot task stage to the one-hot local cell input
            (``one_hot`` only; with ``mlp`` list ``stage`` in ``input_keys``).
        table_evaluation (str): ``"auto"`` evaluates a batch of at least twice as many rows as
            input values as a table over the registered options when that table has no more
            rows than the batch, else over the batch's distinct options when that one has no
            more rows than the batch; other batches row by row;
            ``"registered"``, ``"distinct"`` and ``"rows"`` force one way (under ``vmap`` every
            way is row by row). Speed only: every way computes the same function. The ``mlp``
            encoder has no table: ``"auto"`` or ``"rows"``, both row by row.
        encoder (str): ``"one_hot"`` reads ``local_cell`` (and ``stage`` with ``use_stage``) as
            one-hot positions; ``"mlp"`` reads the tensors at ``input_keys``, each cast to
            float32 and flattened over its event dims (a ``[*B]`` key is one feature, a
            ``[*B, 2]`` one two), concatenated in order: an env's own observations, without a
            compression's ``local_cell``.
        input_keys (list[str]): the observation keys the ``mlp`` encoder reads, e.g.
            ``["position", "stage"]``; empty with ``one_hot``.
        option_storage (str): which options' layers are stored. ``"on_demand"`` holds the
            registered options' (in blocks of ``OPTION_BLOCK``) and adds more as options are
            discovered (:meth:`OptionWorkers.hold_options`), so an update's cost follows the
            options found, not the registry's capacity: for a policy that stays in its process
            (a one-process ``Collector``); once its weights are shared with another process (a
            multi-process collector maps them into shared memory of a fixed size), growing
            raises. ``"full"`` stores every option id's layers from the start: fixed shapes,
            safe under any collector. ``"auto"`` is ``"full"``, whoever builds the collector;
            the recipes make it ``"on_demand"`` with their one-process collector
            (``collector.kind=single``). Either way an option's layers start from the same
            values and a run's numbers are the same. Exploration options have no layers.
    """

    architecture: str = "separate"
    hidden: int = 64
    trunk_layers: int = 1
    head_layers: int = 1
    trunk_sharing: str = "region"
    use_stage: bool = False
    table_evaluation: str = "auto"
    encoder: str = "one_hot"
    input_keys: list[str] = field(default_factory=list)
    option_storage: str = "auto"

    def __post_init__(self) -> None:
        if self.architecture not in ARCHITECTURES:
            raise ValueError(
                f"worker.architecture must be one of {ARCHITECTURES}, got {self.architecture!r}."
            )
        if self.trunk_sharing not in TRUNK_SHARINGS:
            raise ValueError(
                f"worker.trunk_sharing must be one of {TRUNK_SHARINGS}, got {self.trunk_sharing!r}."
            )
        if self.table_evaluation not in TABLE_EVALUATIONS:
            raise ValueError(
                f"worker.table_evaluation must be one of {TABLE_EVALUATIONS}, "
                f"got {self.table_evaluation!r}."
            )
        for name in ("hidden", "trunk_layers", "head_layers"):
            if getattr(self, name) < 1:
                raise ValueError(f"worker.{name} must be >= 1, got {getattr(self, name)}.")
        if self.encoder not in ENCODERS:
            raise ValueError(f"worker.encoder must be one of {ENCODERS}, got {self.encoder!r}.")
        if self.option_storage not in OPTION_STORAGES:
            raise ValueError(
                f"worker.option_storage must be one of {OPTION_STORAGES}, "
                f"got {self.option_storage!r}."
            )
        if self.encoder == "one_hot" and self.input_keys:
            raise ValueError(
                "worker.input_keys must be empty with worker.encoder='one_hot' (it reads "
                f"local_cell), got {self.input_keys!r}."
            )
        if self.encoder == "mlp":
            if not self.input_keys:
                raise ValueError(
                    "worker.input_keys must list the observation keys that worker.encoder='mlp' "
                    "reads, got []."
                )
            if self.use_stage:
                raise ValueError(
                    "worker.use_stage is for worker.encoder='one_hot'; with 'mlp' list 'stage' in "
                    "worker.input_keys instead."
                )
            if self.table_evaluation not in ("auto", "rows"):
                raise ValueError(
                    "worker.table_evaluation must be 'auto' or 'rows' with worker.encoder='mlp' "
                    f"(a dense input has no table), got {self.table_evaluation!r}."
                )


class OptionNetwork(nn.Module):
    """Maps an option's inputs to ``out_features`` outputs of that option.

    The inputs are the tensors at the workers' ``in_keys``, in that order: ``(local_cell,
    option[, stage])`` with the ``one_hot`` encoder, ``(option, *input_keys)`` with ``mlp``; of
    any batch shape ``[*B]`` (an ``mlp`` input ``[*B, *event]``). The output is
    ``[*B, out_features]``. Exploration options output zeros (uniform logits) and pass no
    gradient.

    ``num_cells`` sizes the one-hot input and ``in_features`` (the width of the concatenated
    ``input_keys``) the dense one; each is read by its encoder only.

    The per-option stacks (the heads, and the trunks of ``separate``) hold layer ``id -
    num_regions`` of option ``id``: exploration options (the first ``num_regions`` ids) have
    none. With ``config.option_storage`` on demand they hold the registered options' layers;
    :meth:`hold_options` adds more.
    """

    def __init__(
        self,
        registry: OptionRegistry,
        config: WorkerConfig,
        *,
        out_features: int,
        num_cells: int | None = None,
        in_features: int | None = None,
    ) -> None:
        super().__init__()
        self.registry = registry
        self.config = config
        one_hot = config.encoder == "one_hot"
        if one_hot:
            if num_cells is None:
                raise ValueError("num_cells is required with worker.encoder='one_hot'.")
            in_features = self._one_hot_inputs(num_cells)
        elif in_features is None:
            raise ValueError(
                "in_features (the features of worker.input_keys) is required with "
                "worker.encoder='mlp'."
            )
        self.in_features = in_features
        # one layer per trained option id (at least one, which exploration rows read and mask)
        self.option_layers = max(registry.capacity - registry.num_regions, 1)
        self.first_option = registry.capacity - self.option_layers
        per_option = {
            "count": self.option_layers,
            "held": self._layers_for(registry.num_options),
            "draw_offset": self.first_option,
        }
        trunk_count = {"region": {"count": registry.num_regions}, "global": {"count": 1}}
        self.trunk = StackedMLP(
            **trunk_count.get(self._trunk_index_source, per_option),
            sizes=[in_features] + [config.hidden] * config.trunk_layers,
            activate_output=True,
            multi_hot_input=one_hot,
        )
        self.head = StackedMLP(
            **per_option,
            sizes=[config.hidden] * config.head_layers + [out_features],
            activate_output=False,
        )
        registry.on_register(self.hold_options)
        self.register_load_state_dict_post_hook(_hold_after_load)

    def _one_hot_inputs(self, num_cells: int) -> int:
        """Sets up the table of the one-hot input values; returns the input's width."""
        self.num_cells = num_cells
        num_stages = self.num_stages = self.registry.num_stages
        self.num_inputs = num_cells * (num_stages if self.config.use_stage else 1)
        # With the stage, every input value as the positions of its ones, [cell, num_cells +
        # stage], numbered cell * num_stages + stage; without it the one-hot cells in order.
        positions = None
        if self.config.use_stage:
            cells = torch.arange(num_cells).repeat_interleave(num_stages).unsqueeze(-1)
            stages = num_cells + torch.arange(num_stages).repeat(num_cells).unsqueeze(-1)
            positions = torch.cat([cells, stages], -1)
        self.register_buffer("input_positions", positions, persistent=False)
        return num_cells + (num_stages if self.config.use_stage else 0)

    @property
    def _trunk_index_source(self) -> str:
        return "separate" if self.config.architecture == "separate" else self.config.trunk_sharing

    def _layers_for(self, num_options: int) -> int:
        """Layers each per-option stack stores for ``num_options`` registered options."""
        if self.config.option_storage != "on_demand":
            return self.option_layers
        trained = max(num_options - self.first_option, 1)
        return min(self.option_layers, math.ceil(trained / OPTION_BLOCK) * OPTION_BLOCK)

    def hold_options(self, num_options: int) -> bool:
        """Stores the layers of ``num_options`` registered options (never fewer than now);
        whether any were added. The registry calls it on every registration and load; an
        optimiser over these parameters then needs :meth:`fit_optimizer_state`."""
        return self._hold(max(self._layers_for(num_options), self.head.held))

    def _hold(self, layers: int) -> bool:
        return any([stack.hold(layers) for stack in self._per_option_stacks])

    @property
    def _per_option_stacks(self) -> tuple[StackedMLP, ...]:
        separate = self._trunk_index_source == "separate"
        return (self.head, self.trunk) if separate else (self.head,)

    def fit_optimizer_state(self, optimizer: torch.optim.Optimizer) -> None:
        """``optimizer``'s state of these parameters fitted to the layers held: zeros for layers
        it has none of (the state of a layer never trained); layers are added first for state
        rows past them (a loaded optimiser over fresh networks), as a stack allocated whole
        would have had them."""
        stacks = self._per_option_stacks
        rows = max(stack.optimizer_rows(optimizer) for stack in stacks)
        self._hold(max(rows, self.head.held))
        for stack in (self.trunk, self.head):
            stack.fit_optimizer_state(optimizer)

    def _layer(self, option: Tensor | slice) -> Tensor | slice:
        """The per-option stacks' layer of each option id (exploration ids: layer 0, masked)."""
        if isinstance(option, slice):
            return slice(option.start - self.first_option, option.stop - self.first_option)
        return (option - self.first_option).clamp_min(0)

    def _trunk_index(self, option: Tensor) -> Tensor:
        source = self._trunk_index_source
        if source == "separate":
            return self._layer(option)
        if source == "region":
            return self.registry.start_region[option]
        return torch.zeros_like(option)

    def _is_exploration(self, option: Tensor | slice) -> Tensor:
        return self.registry.kind[option] == EXPLORATION

    def _table(self, option: Tensor) -> tuple[Tensor | slice, Tensor] | None:
        """The options of the table a batch is evaluated as (a slice of the registered ids or the
        batch's distinct ids) and each row's place among them; ``None`` for row by row (see
        ``WorkerConfig.table_evaluation``)."""
        mode, rows, num_inputs = self.config.table_evaluation, option.numel(), self.num_inputs
        # Under vmap (TorchRL's value estimators call the critic so, over stacked copies of its
        # parameters and buffers) neither the number of registered options nor a batch's
        # distinct options can be read as a size. torch 2.13 has no public test for a vmapped
        # tensor (torch.func offers none; reading a size under vmap raises instead), so the
        # functorch binding behind torch.func.vmap is asked.
        if mode == "rows" or torch._C._functorch.is_batchedtensor(option):
            return None
        # A small batch (a collector step) goes row by row without reading the registry's
        # count, a device-to-host copy.
        if mode == "auto" and rows < 2 * num_inputs:
            return None
        # ids below first_option are the exploration options, whose outputs are zeros: the
        # registered table starts after them and their rows get a negative place
        first, registered = self.first_option, self.registry.num_options
        trained = registered - first
        if trained > 0 and (
            mode == "registered" or (mode == "auto" and trained * num_inputs <= rows)
        ):
            return slice(first, registered), option - first
        options, inverse = torch.unique(option, return_inverse=True)
        if mode == "auto" and options.numel() * num_inputs > rows:
            return None
        return options, inverse

    def _table_hidden(self, options: Tensor | slice) -> Tensor:
        """Trunk output of each option on every input value, ``[options, input values, hidden]``:
        every trunk is evaluated once (per option, per region or the one) and repeated."""
        source = self._trunk_index_source
        if source == "separate":
            return self.trunk.forward_blocks(self.input_positions, self._layer(options))
        trunks = self.trunk.forward_blocks(self.input_positions, slice(None))
        starts = self.registry.start_region[options]
        if source == "region":
            return trunks.index_select(0, starts)
        return trunks.expand(starts.numel(), -1, -1)

    def forward(self, *inputs: Tensor) -> Tensor:
        """Each row's outputs under its own option (``inputs`` as in the class docstring)."""
        if self.config.encoder == "mlp":
            option, *features = inputs
            return self._forward_dense(option, features)
        return self._forward_one_hot(*inputs)

    def _rows(self, x: Tensor, option: Tensor) -> Tensor:
        """Row ``n`` of ``x`` (one-hot positions or dense features) through the trunk and head
        of option ``option[n]``; exploration rows are zeros."""
        out = self.head(self.trunk(x, self._trunk_index(option)), self._layer(option))
        return out.masked_fill(self._is_exploration(option).unsqueeze(-1), 0.0)

    def _forward_dense(self, option: Tensor, features: list[Tensor]) -> Tensor:
        rows = option.numel()
        # each key's event dims flattened (a [*B] key is one feature); explicit sizes, as
        # reshape(rows, -1) is ambiguous for an empty batch
        x = torch.cat(
            [
                feature.to(torch.float32).reshape(rows, math.prod(feature.shape[option.ndim :]))
                for feature in features
            ],
            -1,
        )
        if x.shape[-1] != self.in_features:
            raise ValueError(
                f"worker.input_keys {self.config.input_keys} hold {x.shape[-1]} features, the "
                f"network was built for in_features={self.in_features}."
            )
        out = self._rows(x, option.reshape(-1))
        return out.reshape(*option.shape, out.shape[-1])

    def _forward_one_hot(
        self, local_cell: Tensor, option: Tensor, stage: Tensor | None = None
    ) -> Tensor:
        batch_shape = option.shape
        option, local_cell = option.reshape(-1), local_cell.reshape(-1)
        table = self._table(option)
        if table is None:
            hot = local_cell.unsqueeze(-1)
            if self.config.use_stage:
                hot = torch.cat([hot, self.num_cells + stage.reshape(-1, 1)], -1)
            out = self._rows(hot, option)
        else:
            options, inverse = table
            values = self.head.forward_blocks(self._table_hidden(options), self._layer(options))
            values = values.masked_fill(self._is_exploration(options).view(-1, 1, 1), 0.0)
            value_index = (
                local_cell * self.num_stages + stage.reshape(-1)
                if self.config.use_stage
                else local_cell
            )
            row = inverse.clamp_min(0) * self.num_inputs + value_index
            out = values.flatten(0, 1).index_select(0, row)
            out = out.masked_fill((inverse < 0).unsqueeze(-1), 0.0)
        return out.reshape(*batch_shape, out.shape[-1])

    def parameter_count(self, *, active_only: bool = True) -> int:
        """Parameters serving the trained options (active, not exploration), or all those stored.

        Trunks count once per option (``separate``), once per start region of those options
        (``multihead``, ``"region"``) or once (``"global"``).
        """
        if not active_only:
            return sum(parameter.numel() for parameter in self.parameters())
        trained = self.registry.active & (self.registry.kind != EXPLORATION)
        num_options = int(trained.sum())
        if num_options == 0:
            return 0
        num_trunks = int(self._trunk_index(trained.nonzero().squeeze(-1)).unique().numel())
        return (
            num_trunks * self.trunk.parameters_per_network
            + num_options * self.head.parameters_per_network
        )


def _hold_after_load(network: OptionNetwork, incompatible_keys) -> None:
    """A load holds the saved layers (:meth:`StackedLinear._load_from_state_dict`): storage that
    is not on demand gets the rest back, from the loaded initial draw, so it stays whole."""
    if not network.head.layers[0].weight.is_meta:  # a stateless copy holds no values
        network.hold_options(network.registry.num_options)


class _TensorOutputs:
    """Mixin for a ``TensorDictModule`` whose network returns plain tensors: writes them as
    they are. ``TensorDictModule`` passes every output through ``TensorDict.from_any``, which
    for a tensor ends in an ``importlib`` lookup of pandas (about 60 us per output, dozens of
    network calls per collected batch).

    This overrides ``TensorDictModule._write_to_tensordict``, a private method of tensordict
    0.15.7: it is the one place that writes a module's outputs, and no public argument skips
    the ``from_any`` conversion. Anything but the plain case (an output tensordict, out keys,
    ``inplace`` other than ``True``) goes to tensordict's own method.
    """

    def _write_to_tensordict(self, tensordict, tensors, tensordict_out=None, out_keys=None):
        if tensordict_out is not None or self.inplace is not True:
            return super()._write_to_tensordict(tensordict, tensors, tensordict_out, out_keys)
        out_keys = self.out_keys_source if out_keys is None else out_keys
        for key, tensor in zip(out_keys, tensors, strict=True):
            tensordict.set(key, tensor)
        return tensordict


class _OptionModule(_TensorOutputs, TensorDictModule):
    """``TensorDictModule`` of an :class:`OptionNetwork`."""


class _OptionValue(_TensorOutputs, ValueOperator):
    """``ValueOperator`` of an :class:`OptionNetwork`."""


class OptionWorkers(SetKeysMixin, nn.Module):
    """The workers as standard TorchRL modules: :attr:`actor` and :attr:`value`.

    :attr:`actor` is a :class:`~torchrl.modules.ProbabilisticActor` (categorical over
    ``num_actions``) writing ``action`` and ``action_log_prob``; :attr:`value` a
    :class:`~torchrl.modules.ValueOperator` writing ``state_value``. Both read ``local_cell``,
    ``option`` (and ``stage`` when ``config.use_stage``) with the ``one_hot`` encoder, and
    ``option`` and ``config.input_keys`` with ``mlp``, so TorchRL losses train them unchanged.
    ``set_keys`` renames any of these keys (``input_keys`` are named in the config); build the
    losses after it (it rebuilds the two wrappers around the same networks).

    ``num_cells`` (the ``local_cell`` values) sizes the ``one_hot`` input, ``in_features`` (the
    features of ``input_keys`` together) the ``mlp`` one; the other encoder ignores it.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_hrl.options import OptionRegistry, OptionWorkers, WorkerConfig
        >>> registry = OptionRegistry(num_regions=4, capacity=16)
        >>> registry.register_navigation(torch.tensor([0, 0]), torch.tensor([1, 2]))
        tensor([4, 5])
        >>> workers = OptionWorkers(registry, WorkerConfig(architecture="multihead"),
        ...                         num_cells=16, num_actions=4)
        >>> workers.parameter_count()
        {'policy': 1608, 'value': 1218}
        >>> td = TensorDict(
        ...     {"local_cell": torch.tensor([3, 7]), "option": torch.tensor([4, 5])}, [2])
        >>> sorted(workers.value(workers.actor(td)).keys())
        ['action', 'action_log_prob', 'local_cell', 'logits', 'option', 'state_value']
    """

    @dataclass
    class _AcceptedKeys:
        """Keys of the workers (change with ``set_keys``).

        Attributes:
            local_cell: the one-hot input's index. option: the running option's id.
            stage: the task stage (read with ``use_stage``). logits, action, action_log_prob:
            the actor's outputs. state_value: the critic's output.
        """

        local_cell: NestedKey = keys.LOCAL_CELL
        option: NestedKey = keys.OPTION
        stage: NestedKey = keys.STAGE
        logits: NestedKey = keys.LOGITS
        action: NestedKey = keys.ACTION
        action_log_prob: NestedKey = keys.ACTION_LOG_PROB
        state_value: NestedKey = keys.STATE_VALUE

    def __init__(
        self,
        registry: OptionRegistry,
        config: WorkerConfig,
        *,
        num_actions: int,
        num_cells: int | None = None,
        in_features: int | None = None,
    ) -> None:
        super().__init__()
        self.config = config

        def network(out_features: int) -> OptionNetwork:
            return OptionNetwork(
                registry,
                config,
                out_features=out_features,
                num_cells=num_cells,
                in_features=in_features,
            )

        self._wrap(network(num_actions), network(1))

    def _wrap(self, policy_network: OptionNetwork, value_network: OptionNetwork) -> None:
        k, config = self.tensor_keys, self.config
        if config.encoder == "mlp":
            in_keys = [k.option, *config.input_keys]
        else:
            in_keys = [k.local_cell, k.option] + ([k.stage] if config.use_stage else [])
        self.actor = ProbabilisticActor(
            _OptionModule(policy_network, in_keys=in_keys, out_keys=[k.logits]),
            in_keys=[k.logits],
            out_keys=[k.action],
            distribution_class=torch.distributions.Categorical,
            # The logits are finite by construction and the actions are the actor's own; the
            # checks would add half the cost of the distribution to every loss and step.
            distribution_kwargs={"validate_args": False},
            return_log_prob=True,
            log_prob_key=k.action_log_prob,
        )
        self.value = _OptionValue(value_network, in_keys=in_keys, out_keys=[k.state_value])

    def _keys_changed(self) -> None:
        self._wrap(self.policy_network, self.value_network)

    @property
    def policy_network(self) -> OptionNetwork:
        return self.actor.module[0].module

    @property
    def value_network(self) -> OptionNetwork:
        return self.value.module

    def hold_options(self, num_options: int) -> bool:
        """Stores the layers of ``num_options`` registered options in both networks
        (:meth:`OptionNetwork.hold_options`, which the registry calls on every registration and
        load); whether any were added."""
        grown = [network.hold_options(num_options) for network in self._networks]
        return any(grown)

    @property
    def layers_held(self) -> int:
        """Layers each per-option stack stores now: it changes when options are registered past
        them, and an optimiser's state must then be fitted (:meth:`fit_optimizer_state`;
        :class:`~torchrl_hrl.experiment.HRLUpdater` does it after every discovery). A module
        holding a copy of the parameters (a target network) must be rebuilt after a growth."""
        return self.policy_network.head.held

    def make_optimizer(self, *, lr: float = 7e-4, eps: float = 1e-8) -> torch.optim.Adam:
        """Adam over both networks' parameters, with the recipe's ``loss.lr`` and
        ``loss.adam_eps`` as defaults; fused (one kernel for every parameter tensor: on CPU
        about 6x faster than Adam's loop)."""
        return torch.optim.Adam(self.parameters(), lr=lr, eps=eps, fused=True)

    def fit_optimizer_state(self, optimizer: torch.optim.Optimizer) -> None:
        """``optimizer``'s state fitted to the layers both networks hold (after
        :meth:`hold_options` added some, or after a load)."""
        for network in self._networks:
            network.fit_optimizer_state(optimizer)

    @property
    def _networks(self) -> tuple[OptionNetwork, OptionNetwork]:
        return self.policy_network, self.value_network

    def parameter_count(self, *, active_only: bool = True) -> dict[str, int]:
        """Parameters of the policy and value networks (:meth:`OptionNetwork.parameter_count`)."""
        return {
            "policy": self.policy_network.parameter_count(active_only=active_only),
            "value": self.value_network.parameter_count(active_only=active_only),
        }
