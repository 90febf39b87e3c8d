"""Per-episode accounting across the B grids of collector batches."""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from tensordict import TensorDictBase

from torchrl_hrl import keys

EPISODE_FIELDS = (
    "episode",
    "task_reward",
    "steps",
    "optimal_steps",
    "solved",
    "wall_s",
    "env_steps",
)


def ended_episodes(
    batch: TensorDictBase, *, env_steps: int, rows_per_step: int
) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
    """The episodes that ended in ``batch`` (``[B, T]``) in the order they ended (time step
    first, then row), as :class:`EpisodeLog`'s columns but ``episode`` and ``wall_s``, and the
    row of each: ``env_steps`` frames having been collected before the batch, and
    ``rows_per_step`` of them at each of its steps."""
    nxt = batch.get("next")
    done = nxt.get(keys.DONE).squeeze(-1)
    # time-major order: episodes that ended earlier in the batch are counted first
    t_index, b_index = done.transpose(0, 1).nonzero(as_tuple=True)
    terminated = nxt.get(keys.TERMINATED).squeeze(-1)[b_index, t_index]
    # the stage reached (on Key-Door-Treasure has_key + door_open) and the goal
    task_reward = nxt.get(keys.STAGE)[b_index, t_index].long() + terminated.long()
    optimal = nxt.get(keys.OPTIMAL_STEPS, None)
    optimal = torch.zeros_like(done, dtype=torch.long) if optimal is None else optimal
    columns = {
        "task_reward": task_reward,
        # torchrl's StepCounter writes [B, T, 1]
        "steps": nxt.get(keys.ELAPSED_STEPS).reshape(done.shape)[b_index, t_index],
        "optimal_steps": optimal.reshape(done.shape)[b_index, t_index],
        "solved": terminated.long(),
        "env_steps": env_steps + (t_index + 1) * rows_per_step,
    }
    return columns, b_index


@dataclass
class EpisodeLog:
    """Finished episodes in the order they ended (time step first, then grid index).

    ``task_reward`` counts the sub-goals reached: the final ``stage`` plus the goal (on
    Key-Door-Treasure key, door, goal, at most 3), without any bump penalty. ``optimal_steps``
    is the env's yardstick, 0 where it observes none (a gymnasium env of the user's: its steps
    ratio is then the steps themselves). ``env_steps`` is the run's env steps when the episode
    ended: every frame collected up to and including its last step (all ``B`` grids step
    together, so a step ``t`` of a batch counts ``(t + 1) * B`` of its frames). The log stops
    growing at ``limit`` episodes, so a run records exactly ``limit`` episodes whatever the
    batch size; the episodes that ended after them in the same batch are kept aside
    (``past_limit``, saved with the log), and a log loaded with a higher limit (a finished run
    extended) counts them first, as a run with that limit from the start would have.
    """

    #: what :meth:`record` reads of a batch (``OPTIMAL_STEPS`` where the env writes it)
    in_keys = tuple(
        ("next", key)
        for key in (keys.DONE, keys.TERMINATED, keys.STAGE, keys.OPTIMAL_STEPS, keys.ELAPSED_STEPS)
    )

    limit: int | None  # None: no episode budget (the run's env-step budget ends it)
    rows: list[dict] = field(default_factory=list)
    past_limit: list[dict] = field(default_factory=list)

    @property
    def count(self) -> int:
        return len(self.rows)

    @property
    def ended(self) -> int:
        """Every episode that has ended, past the limit too (what the manager's epsilon
        follows, so that it does not depend on the limit)."""
        return len(self.rows) + len(self.past_limit)

    @property
    def full(self) -> bool:
        return self.limit is not None and self.count >= self.limit

    def record(self, batch: TensorDictBase, wall_s: float, env_steps: int = 0) -> list[dict]:
        """Append the episodes that ended in ``batch`` (shape ``[B, T]``, or ``[..., B, T]``
        such as a ``MultiSyncCollector``'s stacked ``[W, B, T]``, whose rows are then taken in
        order), ``env_steps`` frames having been collected before it; return the new rows."""
        if batch.ndim != 2:  # every leading dim is a dim of rows that step together
            batch = batch.reshape(-1, batch.shape[-1])
        columns, _ = ended_episodes(batch, env_steps=env_steps, rows_per_step=batch.shape[0])
        return self.record_columns({k: v.tolist() for k, v in columns.items()}, wall_s)

    def record_columns(self, columns: dict[str, list], wall_s: float) -> list[dict]:
        """:meth:`record` of episodes already read (:func:`ended_episodes`, as lists)."""
        ended = [
            {
                "episode": self.ended + i + 1,
                **{k: columns[k][i] for k in columns},
                "wall_s": round(wall_s, 4),
            }
            for i in range(len(columns["steps"]))
        ]
        self.past_limit.extend(ended)
        return self._count_past_limit()

    def _count_past_limit(self) -> list[dict]:
        """Move the episodes kept aside into the log, up to the limit; return them."""
        wanted = len(self.past_limit) if self.limit is None else max(self.limit - self.count, 0)
        new_rows, self.past_limit = self.past_limit[:wanted], self.past_limit[wanted:]
        self.rows.extend(new_rows)
        return new_rows

    def column(self, name: str) -> torch.Tensor:
        return torch.tensor([row[name] for row in self.rows], dtype=torch.float64)

    def state_dict(self) -> dict:
        return {"rows": list(self.rows), "past_limit": list(self.past_limit)}

    def load_state_dict(self, state: dict) -> None:
        """Restore the rows; the limit stays this run's (a resumed run may ask for more, and
        then counts the episodes kept aside first)."""
        self.rows = list(state["rows"])
        self.past_limit = list(state.get("past_limit", []))  # older checkpoints kept none
        self._count_past_limit()
