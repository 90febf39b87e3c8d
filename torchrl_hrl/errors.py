"""The error that stops a run when a learnt or paid number is not finite.

It lives apart from the trainers so that the modules, data and objectives that make those
numbers can raise it without importing the trainers that import them.
"""

from __future__ import annotations

import torch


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
