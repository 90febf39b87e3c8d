"""Adam over parameters whose rows belong to different runs."""

from __future__ import annotations

from collections.abc import Callable, Iterable

import torch
from torch import Tensor, nn

#: ``row_runs(parameter)``: the run of each of the parameter's rows (its first dim), ``-1`` for
#: a row no run owns (a layer held for an option id not registered yet).
RowRuns = Callable[[nn.Parameter], Tensor]


class RunAdam(torch.optim.Optimizer):
    """Adam (as ``torch.optim.Adam``, without weight decay or amsgrad) for parameters stacked
    by rows, each row owned by one of ``runs`` independent runs.

    ``torch.optim.Adam`` over such stacks would couple the runs twice: one step count per
    tensor (its bias correction then follows every run's updates) and a step of every row
    whenever any run has a loss (moving another run's rows by their momentum). Here each run
    has its own step count, only the rows of the runs named in :meth:`step` change, and the
    gradients are clipped per run, as ``clip_grad_norm_`` would clip that run's alone. The
    moments are per element and fitted like ``Adam``'s when the stacks grow
    (``exp_avg``/``exp_avg_sq``, one row per parameter row).

    Args:
        params: the parameters (every one with rows).
        row_runs: the run of each row of a parameter (:data:`RowRuns`); read at every step, so
            rows may change owner as options are registered.

    Keyword Args:
        runs (int): how many runs.
        lr (float): learning rate. Defaults to ``7e-4``.
        betas (tuple[float, float]): Defaults to ``(0.9, 0.999)``.
        eps (float): Defaults to ``1e-8``.

    Examples:
        >>> import torch
        >>> from torchrl_hrl.runs import RunAdam
        >>> weight = torch.nn.Parameter(torch.ones(2, 3))
        >>> adam = RunAdam([weight], lambda p: torch.tensor([0, 1]), runs=2, lr=0.1)
        >>> weight.grad = torch.ones(2, 3)
        >>> norms = adam.step(torch.tensor([True, False]), max_norm=float("inf"))
        >>> [round(value, 4) for value in weight[:, 0].tolist()]  # only run 0's row moved
        [0.9, 1.0]
    """

    def __init__(
        self,
        params: Iterable[nn.Parameter],
        row_runs: RowRuns,
        *,
        runs: int,
        lr: float = 7e-4,
        betas: tuple[float, float] = (0.9, 0.999),
        eps: float = 1e-8,
    ) -> None:
        if runs < 1:
            raise ValueError(f"runs must be >= 1, got {runs}.")
        super().__init__(params, {"lr": lr, "betas": betas, "eps": eps})
        self.row_runs = row_runs
        self.runs = runs

    def _owned(self) -> list[tuple[nn.Parameter, Tensor]]:
        return [
            (p, self.row_runs(p))
            for group in self.param_groups
            for p in group["params"]
            if p.grad is not None
        ]

    @torch.no_grad()
    def run_grad_norms(self) -> Tensor:
        """Each run's gradient norm over its rows, ``[runs]``."""
        owned = self._owned()
        device = owned[0][0].device if owned else None
        squares = torch.zeros(self.runs, dtype=torch.float32, device=device)
        for parameter, run in owned:
            per_row = parameter.grad.pow(2).reshape(parameter.shape[0], -1).sum(1)
            squares.index_add_(0, run.clamp_min(0), per_row.float() * (run >= 0))
        return squares.sqrt()

    @torch.no_grad()
    def step(  # type: ignore[override]
        self, stepping: Tensor, *, max_norm: float, norms: Tensor | None = None
    ) -> Tensor:
        """One Adam step of the runs where ``stepping`` (bool ``[runs]``) is set, each run's
        gradient first scaled by ``min(1, max_norm / (its norm + 1e-6))`` (``clip_grad_norm_``'s
        rule; ``inf`` does not clip). ``norms``: :meth:`run_grad_norms`, when already read.
        Returns the runs' gradient norms before clipping."""
        norms = self.run_grad_norms() if norms is None else norms
        stepping = stepping.to(norms.device)
        scale = (max_norm / (norms + 1e-6)).clamp(max=1.0)
        for group in self.param_groups:
            beta1, beta2 = group["betas"]
            for parameter in group["params"]:
                if parameter.grad is None:
                    continue
                state = self.state[parameter]
                if not state:
                    state["exp_avg"] = torch.zeros_like(parameter)
                    state["exp_avg_sq"] = torch.zeros_like(parameter)
                    state["run_step"] = torch.zeros(
                        self.runs, dtype=torch.long, device=parameter.device
                    )
                # a run's count moves with its steps, as one Adam's would over its own stacks
                steps = state["run_step"]
                steps += stepping.long()
                run = self.row_runs(parameter)
                owner = run.clamp_min(0)
                rows = (run >= 0) & stepping[owner]
                if not bool(rows.any()):
                    continue
                # per-row factors (a row of a run that does not step gets 0 and stays as it is):
                # nine passes over the parameter, against about twenty with torch.where
                shape = (-1,) + (1,) * (parameter.ndim - 1)
                moving = rows.to(parameter.dtype).view(shape)
                grad = parameter.grad * scale[owner].to(parameter.dtype).view(shape)
                exp_avg, exp_avg_sq = state["exp_avg"], state["exp_avg_sq"]
                exp_avg.lerp_(grad, (1 - beta1) * moving)
                exp_avg_sq.lerp_(grad * grad, (1 - beta2) * moving)
                step = steps[owner].clamp_min(1).to(parameter.dtype)
                bias_correction2_sqrt = (1 - beta2**step).sqrt().view(shape)
                step_size = (group["lr"] / (1 - beta1**step)).view(shape) * moving
                denom = exp_avg_sq.sqrt().div_(bias_correction2_sqrt).add_(group["eps"])
                parameter.addcdiv_(exp_avg * step_size, denom, value=-1.0)
        return norms
