"""The errors of bad inputs: a learnt or paid number that is not finite, a key that is missing.

They live apart from the trainers so that the modules, data and objectives can raise them
without importing the trainers that import them.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey


class NonFiniteUpdateError(FloatingPointError):
    """A learnt or paid number (a loss, gradient norm, reward, return, priority or Q-value) was
    nan or inf: what it would have changed is left as it was, so the last checkpoint resumes."""


def check_finite(where: str, *quantities: tuple[str, torch.Tensor]) -> None:
    """Raises :class:`NonFiniteUpdateError` ``"<where>: <name> is <value>"`` for the first of
    ``quantities`` (``(name, tensor)`` pairs) holding a nan or inf; one read-back in all when
    every one is finite."""
    finite = torch.stack([torch.isfinite(value).all() for _, value in quantities])
    if bool(finite.all()):
        return
    name, value = quantities[int((~finite).nonzero()[0])]
    bad = value.detach().flatten()[~torch.isfinite(value.detach().flatten())][0]
    raise NonFiniteUpdateError(f"{where}: {name} is {float(bad)}")


class MissingKeysError(KeyError):
    """A module got a tensordict without keys it reads; the message, one line, names them."""

    def __str__(self) -> str:
        return str(self.args[0])


def require_keys(
    tensordict: TensorDictBase, keys: Sequence[NestedKey], owner: str, hint: str
) -> list[torch.Tensor]:
    """The tensors at ``keys``, or :class:`MissingKeysError` ``"<owner> needs <missing> in its
    input tensordict. <hint>"`` naming every one that is absent (``hint``: what writes them)."""
    values = [tensordict.get(key, None) for key in keys]
    missing = [key for key, value in zip(keys, values) if value is None]
    if missing:
        raise MissingKeysError(f"{owner} needs {missing} in its input tensordict. {hint}")
    return values
