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

    A step is one call of torch's fused Adam kernel (``torch._fused_adam_``, what
    ``torch.optim.Adam(fused=True)`` runs) over the rows of the runs that step, a view per span
    of consecutive rows whose runs have the same count, with that count. Over 500 option layers
    of 10 runs, a view per span of one run's rows halved the step against about twenty
    elementwise passes over every stack with per-row factors (docs/BENCHMARKS.md, "Seeds in one
    process"); torch's functional ``adam`` over the same rows costs more than both, in its
    per-tensor Python work. While every run learns, the runs step together and their counts
    stay equal (a run with nothing to learn from in an update sits it out and stays one behind),
    so a stack's registered rows go as one view or a few. The kernel rounds an element by where
    it lies in its view (its vectorised body or its scalar tail), so a row's last bits follow
    which rows share its view: no run reads another's values, but a group of several runs is
    not bit for bit the same from one grouping of views to another.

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
        self._row_views: dict[nn.Parameter, _RowViews] = {}
        # id of a row_runs tensor: (it, a copy, its rows' runs with 0 for none, 1.0 where a run
        # owns the row); the parameters of one network share one such tensor
        self._owners: dict[int, tuple[Tensor, Tensor, Tensor, Tensor]] = {}

    def _owners_of(self, run: Tensor, checked: dict[int, Tensor]) -> tuple[Tensor, Tensor]:
        """``run.clamp_min(0)`` and ``run >= 0`` (as float32) of a :data:`RowRuns` tensor, kept
        while the same tensor comes back unchanged (compared once per call: ``checked`` holds
        the tensors compared, by id, and keeps them alive so that no id is reused)."""
        kept = self._owners.get(id(run))
        if checked.get(id(run)) is not run:
            if kept is None or kept[0] is not run or not torch.equal(kept[1], run):
                if len(self._owners) > 64:  # owners changed many times: drop the old ones
                    self._owners.clear()
                owner, owned_row = run.clamp_min(0), (run >= 0).float()
                kept = self._owners[id(run)] = (run, run.clone(), owner, owned_row)
            checked[id(run)] = run
        return kept[2], kept[3]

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
        checked: dict[int, Tensor] = {}
        for parameter, run in owned:
            per_row = parameter.grad.pow(2).reshape(parameter.shape[0], -1).sum(1)
            owner, owned_row = self._owners_of(run, checked)
            squares.index_add_(0, owner, per_row.float() * owned_row)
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
        steps = tuple(stepping.tolist())
        scale = (max_norm / (norms + 1e-6)).clamp(max=1.0)
        # (id of a row_runs tensor, dtype): (that tensor, each row's gradient scale)
        scales: dict[tuple[int, torch.dtype], tuple[Tensor, Tensor]] = {}
        checked: dict[int, Tensor] = {}
        for group in self.param_groups:
            rows: tuple[list[Tensor], ...] = ([], [], [], [], [])
            for parameter in group["params"]:
                if parameter.grad is None:
                    continue
                state = self.state[parameter]
                if not state:
                    state["exp_avg"] = torch.zeros_like(parameter)
                    state["exp_avg_sq"] = torch.zeros_like(parameter)
                    state["run_step"] = torch.zeros(
                        self.runs, dtype=torch.float32, device=parameter.device
                    )
                # a run's count moves with its steps, as one Adam's would over its own stacks
                state["run_step"] += stepping
                run = self.row_runs(parameter)
                views = self._views(parameter, state)
                shape = (-1,) + (1,) * (parameter.ndim - 1)
                cached = scales.get((id(run), parameter.dtype))
                if cached is None or cached[0] is not run:
                    scaled = scale[self._owners_of(run, checked)[0]].to(parameter.dtype)
                    cached = scales[id(run), parameter.dtype] = (run, scaled)
                torch.mul(parameter.grad, cached[1].view(shape), out=views.grad)
                counts = tuple(state["run_step"].tolist())
                selected = views.stepping_rows(run, steps, counts)
                for kept, more in zip(rows, selected, strict=True):
                    kept.extend(more)
            if rows[0]:
                beta1, beta2 = group["betas"]
                # one pass over the stepping rows, a view per span of rows that share a count
                torch._fused_adam_(
                    *rows[:4], [], rows[4], lr=group["lr"], beta1=beta1, beta2=beta2,
                    weight_decay=0.0, eps=group["eps"], amsgrad=False, maximize=False,
                )  # fmt: skip
        return norms

    def _views(self, parameter: nn.Parameter, state: dict) -> _RowViews:
        """The row views of ``parameter`` and its state, remade when any was reallocated (the
        stacks grew, or a load)."""
        views = self._row_views.get(parameter)
        if views is None or not views.serves(parameter, state):
            views = self._row_views[parameter] = _RowViews(parameter, state)
        return views


class _RowViews:
    """One parameter's rows as tensors for the fused kernel: the parameter's, its moments', a
    gradient buffer's (each step's gradient is a fresh tensor, so it is copied in, scaled) and
    each run's step count. Consecutive rows of runs with the same count go as one view (10 runs
    of 16x16, 150 episodes: 498 owned rows in 315 spans of one run; one span while the counts
    are equal). Cutting a tensor into views costs about 1.4 us a view (``unbind`` into rows), so
    the views are kept while the tensors behind them stay and the spans do not change."""

    def __init__(self, parameter: nn.Parameter, state: dict) -> None:
        self.grad = torch.empty_like(parameter)
        self._sources = self._storage(parameter, state)
        self._tensors = (parameter.detach(), self.grad, state["exp_avg"], state["exp_avg_sq"])
        self._counts = state["run_step"].unbind(0)
        self._spans: dict[tuple[int, int], tuple[Tensor, ...]] = {}  # (start, stop): views
        # (owners, stepping runs, which runs share a count, the kernel's lists)
        self._selection: tuple[Tensor, tuple, tuple, tuple[list[Tensor], ...]] | None = None

    @staticmethod
    def _storage(parameter: nn.Parameter, state: dict) -> tuple:
        tensors = (parameter, state["exp_avg"], state["exp_avg_sq"], state["run_step"])
        return tuple((tensor.data_ptr(), tensor.shape) for tensor in tensors)

    def serves(self, parameter: nn.Parameter, state: dict) -> bool:
        return self._storage(parameter, state) == self._sources

    def stepping_rows(
        self, run: Tensor, steps: tuple[bool, ...], counts: tuple[float, ...]
    ) -> tuple[list[Tensor], ...]:
        """The rows of the runs that step (``steps``: whether each run does; the parameter,
        gradient and moments), a view per span of consecutive rows whose runs have the same
        count (``counts``: each run's, after this step's), and each span's count (its first
        run's); kept while the owners, the stepping runs and which runs share a count stay
        the same."""
        first: dict[float, int] = {}  # a count: the first run with it
        sharing = tuple(first.setdefault(count, number) for number, count in enumerate(counts))
        kept = self._selection
        if kept is None or kept[1:3] != (steps, sharing) or not torch.equal(kept[0], run):
            owners = run.tolist()
            spans: list[list[int]] = []  # [start, stop, the span's first run]
            for row, owner in enumerate(owners):
                if owner < 0 or not steps[owner]:
                    continue
                last = spans[-1] if spans else None
                if last is not None and last[1] == row and sharing[last[2]] == sharing[owner]:
                    last[1] = row + 1
                else:
                    spans.append([row, row + 1, owner])
            views = {
                (a, b): self._spans.get((a, b)) or tuple(t[a:b] for t in self._tensors)
                for a, b, _ in spans
            }
            self._spans = views
            rows = tuple([views[a, b][i] for a, b, _ in spans] for i in range(4))
            step_counts = [self._counts[owner] for *_, owner in spans]
            kept = self._selection = (run.clone(), steps, sharing, (*rows, step_counts))
        return kept[3]
