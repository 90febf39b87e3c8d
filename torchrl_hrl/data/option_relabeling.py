"""Cuts collector batches into option segments and writes them, with HER-style relabels.

Why not ``torchrl.data.HERReplayBuffer``: it relabels single transitions at *sample* time by
copying an achieved goal stored in the data into the desired-goal key and calling
``reward_fn``. Our goals are option ids, and they do not fit that model: (1) the new goal of a
segment is an option that may not exist yet and must be registered in the
:class:`~torchrl_hrl.options.OptionRegistry` (a side effect, not a stored value); (2) the
relabelled option changes the worker reward only at the segment's last step, and SIL needs the
segment's *discounted return*, which a per-transition ``reward_fn`` at sample time cannot
recompute for the other steps of the segment; (3) the option id is also an input of the critic on
``"next"``, which HER does not rewrite; (4) HER walks episodes of a 1-D storage, so ``[B, T]``
collector batches would need flattening with synthetic row ends, and it samples ~30x slower than
a plain buffer. So relabelling happens once, when a segment is written, as a transform from
collector batches to flat transitions, and the prioritised buffer stays a plain
``TensorDictReplayBuffer``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import partial
from typing import NamedTuple

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torch import Tensor

from torchrl_hrl import keys
from torchrl_hrl.data.segments import segment_returns, steps_to_segment_end
from torchrl_hrl.errors import check_finite, require_keys
from torchrl_hrl.keys import SetKeysMixin
from torchrl_hrl.options.registry import EXPLORATION, NAVIGATION, TASK, OptionKind, OptionRegistry
from torchrl_hrl.options.rewards import (
    DEFAULT_OPTION_REWARDS,
    OptionRewards,
    option_outcome,
)


class OptionSegmentRelabeler(SetKeysMixin):
    """Turns ``[B, T]`` collector batches into flat transitions for the SIL buffer.

    Each env row is cut into option segments at ``("next", "option_end")``. A row's unfinished
    last segment is kept and completed by the next batch, so nothing is lost at batch
    boundaries; segments never cross an episode end because an option ends with its episode.
    Rows are the batch's rows in order, or, when the batch holds ``env_row`` (the row's global
    index, as :class:`~torchrl_hrl.envs.EnvRowIndex` writes it), those ids: then a
    batch may hold any subset of the rows, e.g. one worker's of an asynchronous collector.
    Every finished segment is written as:

    - itself, under its own option id (exploration segments are not: exploration is never
      trained);
    - if it left its start region ``z`` for ``z''``: a success of the navigation option
      ``z -> z''`` (registered if new), unless it already is that option. Its worker reward at the
      last step gets the success bonus in place of the one it earned, e.g. ``+0.8`` instead of
      the ``-0.1`` of a navigation option ``z -> z'`` that went astray;
    - if its last step caused task event ``e`` in region ``z``: a success of the task option
      ``(z, e)`` (``+1``, registered if new), unless it already is that option.

    The bonuses come from :func:`~torchrl_hrl.options.option_outcome`, the very function
    :class:`~torchrl_hrl.options.WorkerReward` rewards the acted option with. Every written
    transition carries the keys of :attr:`stored_keys` (a batch without one of them raises
    :class:`~torchrl_hrl.errors.MissingKeysError` naming them) with ``option`` and
    ``("next", "option")``
    set to the id it is written for, ``sil_return`` ``[N, 1]``: the discounted worker return
    from that step to the end of the segment (computed vectorised, once, when the segment is
    written), and ``relabeled`` ``[N]`` (bool): whether it is a hindsight copy rather than the
    acted option.

    Args:
        registry (OptionRegistry): the options; relabelled options are registered here.

    Keyword Args:
        option_max_steps (int): the options' step limit (``OptionTermination.option_max_steps``); an
            unfinished segment is at most this long. Defaults to ``6``.
        gamma (float): the worker discount. Defaults to ``0.9``, the recipe's ``loss.gamma``.
        rewards (OptionRewards): the end bonuses, as given to ``OptionTermination``.
        worker_keys (sequence of NestedKey): the keys the workers read (``workers.actor.in_keys``),
            also stored at the root and in ``"next"``, so that replayed transitions feed
            workers that read other observations than ``local_cell`` (an ``mlp`` encoder's
            ``input_keys``). Defaults to none beyond :attr:`stored_keys`' own.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_hrl.data import OptionSegmentRelabeler
        >>> from torchrl_hrl.options import OptionRegistry
        >>> registry = OptionRegistry(num_regions=4, capacity=16)
        >>> nav = registry.register_navigation(torch.tensor([0]), torch.tensor([1]))
        >>> batch = TensorDict({  # one grid, one step: option 0 -> 1 landed in region 2
        ...     "local_cell": torch.tensor([[5]]), "option": nav[None],
        ...     "action": torch.tensor([[2]]),
        ...     "region": torch.tensor([[0]]), "stage": torch.tensor([[0]]),
        ...     "option_start_region": torch.tensor([[0]]),
        ...     "option_start_stage": torch.tensor([[0]]), "option_steps": torch.tensor([[0]]),
        ...     "next": {"local_cell": torch.tensor([[1]]), "option": nav[None],
        ...              "option_steps": torch.tensor([[1]]),
        ...              "region": torch.tensor([[2]]), "stage": torch.tensor([[0]]),
        ...              "event": torch.tensor([[0]]), "worker_reward": torch.tensor([[[-0.1]]]),
        ...              "option_end": torch.tensor([[[True]]]),
        ...              "option_terminated": torch.tensor([[[True]]])}}, [1, 1])
        >>> written = OptionSegmentRelabeler(registry)(batch)
        >>> written["option"].tolist(), written["sil_return"].squeeze(-1).tolist()
        ([4, 5], [-0.10000000149011612, 0.800000011920929])
        >>> registry.navigation_id(torch.tensor(0), torch.tensor(2)).item()
        5
    """

    @dataclass
    class _AcceptedKeys:
        """Keys read and written by :class:`OptionSegmentRelabeler` (change with ``set_keys``).

        Stored from the root: ``local_cell``, ``option``, ``action``, ``region``, ``stage``,
        ``option_start_region``, ``option_start_stage``, ``option_steps``; from ``"next"``:
        ``local_cell``, ``option``, ``option_steps``, ``region``, ``stage``, ``event``,
        ``worker_reward``, ``option_end``, ``option_terminated``; from both, the constructor's
        ``worker_keys`` (not renamed here). Written: ``sil_return`` and ``relabeled``. Read when
        present: ``env_row``.
        """

        local_cell: NestedKey = keys.LOCAL_CELL
        option: NestedKey = keys.OPTION
        action: NestedKey = keys.ACTION
        region: NestedKey = keys.REGION
        stage: NestedKey = keys.STAGE
        option_start_region: NestedKey = keys.OPTION_START_REGION
        option_start_stage: NestedKey = keys.OPTION_START_STAGE
        option_steps: NestedKey = keys.OPTION_STEPS
        event: NestedKey = keys.EVENT
        worker_reward: NestedKey = keys.WORKER_REWARD
        option_end: NestedKey = keys.OPTION_END
        option_terminated: NestedKey = keys.OPTION_TERMINATED
        sil_return: NestedKey = keys.SIL_RETURN
        relabeled: NestedKey = keys.RELABELED
        env_row: NestedKey = keys.ENV_ROW

    def __init__(
        self,
        registry: OptionRegistry,
        *,
        option_max_steps: int = 6,
        gamma: float = 0.9,
        rewards: OptionRewards = DEFAULT_OPTION_REWARDS,
        worker_keys: Sequence[NestedKey] = (),
    ) -> None:
        if option_max_steps < 1:
            raise ValueError(f"option_max_steps must be >= 1, got {option_max_steps}.")
        if not 0.0 <= gamma <= 1.0:
            raise ValueError(f"gamma must lie in [0, 1], got {gamma}.")
        self.registry = registry
        self.option_max_steps = option_max_steps
        self.gamma = gamma
        self.rewards = rewards
        self.worker_keys = tuple(worker_keys)
        self._carry: TensorDictBase | None = None
        self._carry_valid: Tensor | None = None
        self.dropped_steps = 0

    @property
    def stored_keys(self) -> tuple[NestedKey, ...]:
        """The keys every written transition carries (besides ``sil_return``, ``relabeled``)."""
        k = self.tensor_keys
        root = (k.local_cell, k.option, k.action, k.region, k.stage)
        root += (k.option_start_region, k.option_start_stage, k.option_steps)
        nxt = (k.local_cell, k.option, k.option_steps, k.region, k.stage, k.event)
        nxt += (k.worker_reward, k.option_end, k.option_terminated)
        root, nxt = (tuple(dict.fromkeys((*part, *self.worker_keys))) for part in (root, nxt))
        return (*root, *(("next", key) for key in nxt))

    def reset(self) -> None:
        """Forgets the unfinished segments (call it when the env rows restart out of band)."""
        self._carry = None
        self._carry_valid = None

    def state_dict(self) -> dict[str, TensorDictBase | Tensor | None]:
        """The held-over unfinished segments, for checkpoints that resume mid-episode."""
        return {"carry": self._carry, "carry_valid": self._carry_valid}

    def load_state_dict(self, state_dict: dict[str, TensorDictBase | Tensor | None]) -> None:
        carry, valid = state_dict["carry"], state_dict["carry_valid"]
        if (carry is None) != (valid is None):
            raise ValueError("state_dict needs both 'carry' and 'carry_valid', or neither.")
        if valid is not None and valid.shape[1] != self.option_max_steps:
            raise ValueError(
                f"state_dict holds segments of up to {valid.shape[1]} steps, this relabeler "
                f"has option_max_steps={self.option_max_steps}."
            )
        self._carry = None if carry is None else carry.clone()
        self._carry_valid = None if valid is None else valid.clone()

    @property
    def pending_steps(self) -> int:
        """Number of steps held over, waiting for their segment to end."""
        return 0 if self._carry_valid is None else int(self._carry_valid.sum())

    def __call__(self, batch: TensorDictBase) -> TensorDictBase:
        """Writes the segments finished in ``batch`` (``[B, T]``); returns flat transitions."""
        if batch.ndim != 2:
            raise ValueError(
                f"batch must have batch dims [B, T] (env rows, time), got {tuple(batch.shape)}."
            )
        require_keys(batch, self.stored_keys, "OptionSegmentRelabeler", keys.WHERE_KEYS_COME_FROM)
        k = self.tensor_keys
        row = batch.get(k.env_row, None)
        rows = None if row is None else row[:, 0]
        data, valid = self._with_carry(batch.select(*self.stored_keys), rows, batch[:, 0])
        end = data["next", k.option_end].squeeze(-1) & valid
        steps_to_end = steps_to_segment_end(end)
        finished = valid & (steps_to_end < end.shape[-1])
        position = torch.arange(end.shape[-1], device=end.device)
        at_end = _SegmentEnds(data, (position + steps_to_end).clamp_max(end.shape[-1] - 1), k)
        if (finished & (at_end.option != data[k.option])).any():
            raise ValueError(
                "the option changed without ('next', 'option_end'): the env rows restarted out "
                "of band (e.g. a rollout that resets); call reset() after such a restart."
            )
        self._keep_unfinished(data, valid & ~finished, rows)

        returns = segment_returns(data["next", k.worker_reward].squeeze(-1), end, self.gamma)
        trained = finished & (self.registry.kind[at_end.option] != EXPLORATION)
        moved = finished & (at_end.next_region != at_end.start_region)
        navigation = _ids_where(
            moved, self.registry.register_navigation, at_end.start_region, at_end.next_region
        )
        caused = finished & (at_end.event > 0)
        task = _ids_where(
            caused, self.registry.register_task, at_end.region, at_end.stage, at_end.event
        )
        relabel = partial(self._relabel, data, returns, steps_to_end, at_end)
        relabels = [
            relabel(
                moved & (navigation != at_end.option), navigation, NAVIGATION, at_end.next_region
            ),
            relabel(caused & (task != at_end.option), task, TASK, at_end.event),
        ]
        return self._write(data, returns, trained, relabels)

    def _with_carry(
        self, batch: TensorDictBase, rows: Tensor | None, first: TensorDictBase
    ) -> tuple[TensorDictBase, Tensor]:
        """Prepends each row's unfinished segment (right-aligned, padded at the front).

        With row ids, a held-over segment that the row's first step does not continue (another
        option, or another step count: the steps in between never arrived, as when an
        asynchronous collector drops a batch the learner was too slow to take) is dropped and
        counted in :attr:`dropped_steps`; it cannot be completed.
        """
        num_rows = batch.shape[0] if rows is None else int(rows.max()) + 1
        width = self.option_max_steps
        if self._carry is None:
            self._carry = self._empty_carry(batch, num_rows)
            self._carry_valid = torch.zeros(num_rows, width, dtype=torch.bool, device=batch.device)
        held = self._carry.shape[0]
        if rows is None and held != num_rows:
            raise ValueError(
                f"batch has {num_rows} env rows but the held-over segments come from {held}; "
                "call reset() when the number of envs changes."
            )
        if num_rows > held:  # row ids not seen before: room for them
            self._carry = torch.cat([self._carry, self._empty_carry(batch, num_rows - held)])
            self._carry_valid = torch.cat(
                [self._carry_valid, self._carry_valid.new_zeros(num_rows - held, width)]
            )
        if rows is None:
            carry, carry_valid = self._carry, self._carry_valid
        else:
            carry, carry_valid = self._carry[rows], self._carry_valid[rows]
            k = self.tensor_keys
            continues = (carry["next", k.option][:, -1] == first[k.option]) & (
                carry["next", k.option_steps][:, -1] == first[k.option_steps]
            )
            lost = carry_valid & ~continues.unsqueeze(-1)
            if lost.any():
                self.dropped_steps += int(lost.sum())
                carry_valid = carry_valid & ~lost
        valid = torch.ones(batch.shape, dtype=torch.bool, device=batch.device)
        return torch.cat([carry, batch], 1), torch.cat([carry_valid, valid], 1)

    def _empty_carry(self, batch: TensorDictBase, rows: int) -> TensorDictBase:
        return torch.zeros_like(batch[:1, :1]).expand(rows, self.option_max_steps).clone()

    def _keep_unfinished(self, data: TensorDictBase, unfinished: Tensor, rows: Tensor | None):
        width = self.option_max_steps
        if unfinished[:, :-width].any():
            raise ValueError(
                f"an option ran more than option_max_steps={width} steps without "
                "('next', 'option_end'); use the step limit of OptionTermination."
            )
        if rows is None:
            self._carry = data[:, -width:].clone()
            self._carry_valid = unfinished[:, -width:].clone()
        else:
            self._carry[rows] = data[:, -width:]
            self._carry_valid[rows] = unfinished[:, -width:]

    def _write(
        self, data: TensorDictBase, returns: Tensor, own: Tensor, relabels: list[_Relabel]
    ) -> TensorDictBase:
        """Flat transitions: the steps in ``own`` as they are, then those of every relabel under
        its option. One gather of all the stored keys, then the rewritten columns."""
        masks = [own, *(relabel.mask for relabel in relabels)]
        rows, cols = (torch.cat(parts) for parts in zip(*(m.nonzero(as_tuple=True) for m in masks)))
        out = data[rows, cols]

        def column(own_values: Tensor, field: str) -> Tensor:
            values = [own_values, *(getattr(relabel, field) for relabel in relabels)]
            return torch.cat([value[mask] for value, mask in zip(values, masks)])

        k = self.tensor_keys
        reward = data["next", k.worker_reward].squeeze(-1)
        out.set(k.option, column(data[k.option], "option"))
        out.set(("next", k.option), column(data["next", k.option], "option"))
        out.set(("next", k.worker_reward), column(reward, "reward").unsqueeze(-1))
        sil_return = column(returns, "returns")
        check_finite("relabelling", ("sil return", sil_return))  # before the buffer keeps it
        out.set(k.sil_return, sil_return.unsqueeze(-1))
        out.set(k.relabeled, column(torch.zeros_like(own), "mask"))
        return out

    def _relabel(
        self,
        data: TensorDictBase,
        returns: Tensor,
        steps_to_end: Tensor,
        at_end: _SegmentEnds,
        mask: Tensor,
        new_option: Tensor,
        new_kind: OptionKind,
        new_target: Tensor,
    ) -> _Relabel:
        """The steps in ``mask`` rewritten as steps of ``new_option`` of ``new_kind``.

        Only the end bonus differs between the two options, so the last step's reward and every
        step's return change by the (discounted) difference of the bonuses.
        """

        def bonus(kind: Tensor, target: Tensor) -> Tensor:
            return option_outcome(
                kind=kind,
                target=target,
                start_region=at_end.start_region,
                next_region=at_end.next_region,
                event=at_end.event,
                ended=torch.ones_like(mask),
                rewards=self.rewards,
            )

        old = bonus(self.registry.kind[at_end.option], self.registry.target[at_end.option])
        change = bonus(torch.full_like(new_option, new_kind), new_target) - old
        reward = data["next", self.tensor_keys.worker_reward].squeeze(-1) + torch.where(
            steps_to_end == 0, change, 0.0
        )
        new_returns = returns + self.gamma**steps_to_end * change
        return _Relabel(mask, new_option, reward, new_returns)


class _Relabel(NamedTuple):
    """Steps (``mask``) rewritten under another option: its id, worker reward and returns."""

    mask: Tensor
    option: Tensor
    reward: Tensor
    returns: Tensor


def _ids_where(mask: Tensor, register, *args: Tensor) -> Tensor:
    """``register(*args[mask])`` at ``mask``, -1 elsewhere (registering only what is needed)."""
    ids = torch.full(mask.shape, -1, dtype=torch.long, device=mask.device)
    if mask.any():
        ids[mask] = register(*(arg[mask] for arg in args))
    return ids


class _SegmentEnds:
    """Per position, what happened at the last step of its segment."""

    def __init__(self, data: TensorDictBase, end_index: Tensor, k) -> None:
        def at_end(key) -> Tensor:
            return data.get(key).gather(1, end_index)

        self.option = at_end(k.option)
        self.start_region = at_end(k.option_start_region)
        self.region = at_end(k.region)
        self.stage = at_end(k.stage)
        self.next_region = at_end(("next", k.region))
        self.event = at_end(("next", k.event))
