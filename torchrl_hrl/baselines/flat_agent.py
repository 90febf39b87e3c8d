"""The flat baselines' actor and critic: MLPs over a one-hot encoding of discrete observations.

A flat agent sees what the hierarchy sees (the agent's cell and the task stage), encoded as
one one-hot vector per observation key: a multi-dimensional integer key such as ``position``
is one one-hot over all its cells, not one per coordinate, so the MLP can tell every cell
apart from its first layer on.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import Tensor, nn
from torchrl.data import Composite
from torchrl.data.tensor_specs import Categorical as CategoricalSpec
from torchrl.modules import MLP, ProbabilisticActor

from torchrl_hrl import keys

#: The key of the encoded observation the actor and the critic read.
FLAT_OBSERVATION = "flat_observation"


@dataclass(frozen=True)
class DiscreteInput:
    """An integer observation: the values of each of its components, and whether it has a
    trailing component dimension (a bounded integer box such as ``position`` does, a
    categorical such as ``stage`` does not)."""

    sizes: tuple[int, ...]
    has_component_dim: bool = False

    @property
    def num_values(self) -> int:
        return math.prod(self.sizes)


def discrete_input(spec: Composite, key: str) -> DiscreteInput:
    """The :class:`DiscreteInput` of observation ``key`` of ``spec`` (read off one batch
    row): ``n`` values for a categorical spec, ``high - low + 1`` per dimension for a bounded
    integer one starting at 0. Raises ``ValueError`` naming the key for anything else."""
    if key not in spec.keys(True, True):
        raise ValueError(
            f"agent.input_keys: {key!r} is not an observation of this env; available: "
            f"{sorted(map(str, spec.keys(True, True)))}"
        )
    leaf = spec[key]
    if isinstance(leaf, CategoricalSpec) and leaf.shape == spec.shape:
        return DiscreteInput((int(leaf.space.n),))
    space = getattr(leaf, "space", None)
    low, high = getattr(space, "low", None), getattr(space, "high", None)
    component_shape = leaf.shape[spec.ndim :]
    if (
        not leaf.dtype.is_floating_point
        and low is not None
        and len(component_shape) == 1
        and bool((low == 0).all())
    ):
        first_high = high.reshape(-1, component_shape[0])[0]
        return DiscreteInput(tuple(int(h) + 1 for h in first_high), has_component_dim=True)
    raise ValueError(
        f"agent.input_keys: {key!r} is not a discrete observation counted from 0 (a flat agent "
        f"one-hot encodes its inputs), got {type(leaf).__name__} of shape {tuple(leaf.shape)}"
    )


class OneHotEncoder(nn.Module):
    """Concatenated one-hot codes of integer inputs, one code per input over all its values.

    Args:
        inputs: what each input is (:class:`DiscreteInput`).

    Examples:
        >>> import torch
        >>> from torchrl_hrl.baselines import DiscreteInput, OneHotEncoder
        >>> encoder = OneHotEncoder([DiscreteInput((3, 2), True), DiscreteInput((2,))])
        >>> encoder(torch.tensor([[2, 1]]), torch.tensor([1]))
        tensor([[0., 0., 0., 0., 0., 1., 0., 1.]])
    """

    def __init__(self, inputs: Sequence[DiscreteInput]) -> None:
        super().__init__()
        self.inputs = list(inputs)
        self.out_features = sum(item.num_values for item in self.inputs)
        offset = 0
        for index, item in enumerate(self.inputs):
            # row-major strides: component i counts prod(sizes[i + 1:])
            sizes = item.sizes
            strides = [math.prod(sizes[i + 1 :]) for i in range(len(sizes))]
            self.register_buffer(f"strides_{index}", torch.tensor(strides), persistent=False)
            self.register_buffer(f"offset_{index}", torch.tensor(offset), persistent=False)
            offset += item.num_values

    def forward(self, *values: Tensor) -> Tensor:
        # one unit per input, set by a scatter into one float tensor: one_hot of each input
        # and their concatenation cost 48x more at 1024 rows (measured: 3.1 ms against 65 us)
        units = []
        for index, (value, item) in enumerate(zip(values, self.inputs)):
            value = value.long()
            if item.has_component_dim:
                value = (value * getattr(self, f"strides_{index}")).sum(-1)
            units.append(value + getattr(self, f"offset_{index}"))
        units = torch.stack(units, -1)
        code = torch.zeros(*units.shape[:-1], self.out_features, device=units.device)
        return code.scatter(-1, units, 1.0)  # out of place: the losses vmap the critic


class FlatActorCritic(nn.Module):
    """A flat agent's policy and critic, each an MLP over the shared one-hot encoding.

    ``actor`` is a TorchRL ``ProbabilisticActor`` (categorical over ``num_actions``, writing
    ``action`` and its log-probability) and ``value`` a module writing ``state_value``: what
    ``ClipPPOLoss``, ``A2CLoss`` and :class:`SILLoss` take.

    Args:
        input_keys: the observations encoded, in order.
        inputs: what each of them is (:func:`discrete_input` reads it off an env's spec).
        num_actions: the env's discrete actions.

    Keyword Args:
        hidden_size: width of the hidden layers.
        num_layers: hidden layers of each network.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_hrl.baselines import DiscreteInput, FlatActorCritic
        >>> inputs = [DiscreteInput((8, 8), True), DiscreteInput((3,))]
        >>> agent = FlatActorCritic(["position", "stage"], inputs, num_actions=4)
        >>> td = TensorDict({"position": torch.tensor([[1, 2]]), "stage": torch.tensor([0])}, [1])
        >>> agent.actor(td)["action"].shape, agent.value(td)["state_value"].shape
        (torch.Size([1]), torch.Size([1, 1]))
    """

    def __init__(
        self,
        input_keys: Sequence[str],
        inputs: Sequence[DiscreteInput],
        num_actions: int,
        *,
        hidden_size: int = 64,
        num_layers: int = 2,
    ) -> None:
        super().__init__()
        if len(input_keys) != len(inputs) or not input_keys:
            raise ValueError(
                f"one DiscreteInput per input key, got {len(input_keys)} keys and "
                f"{len(inputs)} inputs"
            )
        self.input_keys = list(input_keys)
        encoder = OneHotEncoder(inputs)

        def mlp(out_features: int) -> MLP:
            return MLP(
                in_features=encoder.out_features,
                out_features=out_features,
                num_cells=[hidden_size] * num_layers,
                activation_class=nn.Tanh,
            )

        self.actor = ProbabilisticActor(
            TensorDictSequential(
                TensorDictModule(encoder, self.input_keys, [FLAT_OBSERVATION]),
                TensorDictModule(mlp(num_actions), [FLAT_OBSERVATION], [keys.LOGITS]),
            ),
            in_keys=[keys.LOGITS],
            out_keys=[keys.ACTION],
            distribution_class=torch.distributions.Categorical,
            return_log_prob=True,
        )
        self.value = TensorDictSequential(
            TensorDictModule(encoder, self.input_keys, [FLAT_OBSERVATION]),
            TensorDictModule(mlp(1), [FLAT_OBSERVATION], [keys.STATE_VALUE]),
        )

    def parameter_count(self) -> dict[str, int]:
        """Trainable parameters of the policy and of the value network (summary.json)."""
        return {
            "policy": sum(p.numel() for p in self.actor.parameters()),
            "value": sum(p.numel() for p in self.value.parameters()),
        }
