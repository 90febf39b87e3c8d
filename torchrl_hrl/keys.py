"""Every tensordict key the package reads or writes, and how a module takes overrides.

The default names live here once; each module that reads or writes keys declares the ones it
uses in a nested ``_AcceptedKeys`` dataclass whose defaults come from this module, and
:class:`SetKeysMixin` gives it TorchRL's ``set_keys(**overrides)`` (the convention of
``torchrl.objectives.LossModule``), so a pipeline can rename any key end to end.
"""

from __future__ import annotations

import dataclasses
from typing import Any

# --- written by the environment (Key-Door-Treasure; other envs provide their own) ---------
POSITION = "position"  # int64 [*B, 2] agent cell (x, y)
HAS_KEY = "has_key"  # bool [*B]
DOOR_OPEN = "door_open"  # bool [*B]
STAGE = "stage"  # int64 [*B] task stage (torchrl_hrl.envs.kdt.codes.Stage)
PROGRESS = "progress"  # int64 [*B] the highest stage of the episode so far (MiniGrid)
EVENT = "event"  # int64 [*B] task event of the last step (torchrl_hrl.envs.kdt.codes.TaskEvent)
ELAPSED_STEPS = "elapsed_steps"  # int64 [*B] steps taken in the current episode
OPTIMAL_STEPS = "optimal_steps"  # int64 [*B] fewest actions solving the current episode
WORLD = "world"  # int64 [*B] digest of the grid's world: grids of one world share it
ACTION = "action"
REWARD = "reward"
DONE = "done"
TERMINATED = "terminated"
TRUNCATED = "truncated"
IS_INIT = "is_init"  # torchrl's InitTracker

# --- observed by oriented envs (MiniGrid's MiniGridStateObservation) --------------------------
DIRECTION = "direction"  # int64 [*B] the agent's facing, read by the oriented compressions

# --- written by the compression -------------------------------------------------------------
REGION = "region"  # int64 [*B] abstract state
LOCAL_CELL = "local_cell"  # int64 [*B] the cell inside the region (the one-hot workers' input)

# --- the option state a policy carries (declared by option_state_primer) ---------------------
OPTION = "option"  # int64 [*B] id of the running option
OPTION_START_REGION = "option_start_region"  # int64 [*B]
OPTION_START_STAGE = "option_start_stage"  # int64 [*B]
OPTION_STEPS = "option_steps"  # int64 [*B] steps the running option has taken
OPTION_RETURN = "option_return"  # float32 [*B] its discounted env reward so far

# --- written in "next" by OptionTermination (acting side) -------------------------------------
OPTION_END = "option_end"  # bool [*B, 1] the option ended with this transition
OPTION_TERMINATED = "option_terminated"  # bool [*B, 1] ended by its outcome: no bootstrap

# --- written on the learning side -------------------------------------------------------------
WORKER_REWARD = "worker_reward"  # float32 [*B, 1] in "next", by WorkerReward
SIL_RETURN = "sil_return"  # float32 [N, 1] by OptionSegmentRelabeler
ENV_ROW = "env_row"  # int64 [*B] global index of a grid over all collector workers
RELABELED = "relabeled"  # bool [N] a hindsight copy, by OptionSegmentRelabeler
STATE_VALUE = "state_value"  # the worker critic's output
LOGITS = "logits"  # the worker actor's logits
ACTION_LOG_PROB = "action_log_prob"

# --- where they come from: the message of a learner-side module missing a key ----------------
WHERE_KEYS_COME_FROM = (
    "Feed it collector batches of the env stack TransformedEnv(env, Compose(<compression>, "
    "InitTracker(), option_state_primer(env.batch_size), OptionTermination())) run by a "
    "HierarchicalPolicy (region and local_cell: the compression; stage, event: the env; the "
    "option state: the manager; option_end: OptionTermination); docs/ARCHITECTURE.md lists "
    "the keys."
)


class SetKeysMixin:
    """``set_keys(**overrides)`` and ``tensor_keys`` for a module with an ``_AcceptedKeys``
    dataclass, as TorchRL's losses have them.

    A subclass defines ``_AcceptedKeys`` and may override :meth:`_keys_changed` to refresh
    its ``in_keys`` / ``out_keys`` after an override.
    """

    _AcceptedKeys: type

    @property
    def tensor_keys(self) -> Any:
        keys = self.__dict__.get("_tensor_keys")
        if keys is None:
            keys = self._AcceptedKeys()
            self.__dict__["_tensor_keys"] = keys
        return keys

    def set_keys(self, **overrides: Any):
        """Renames keys (names of ``_AcceptedKeys`` fields); returns ``self``."""
        fields = {field.name for field in dataclasses.fields(self._AcceptedKeys)}
        unknown = sorted(set(overrides) - fields)
        if unknown:
            raise ValueError(
                f"{type(self).__name__}.set_keys got unknown key names {unknown}; "
                f"accepted: {sorted(fields)}."
            )
        self.__dict__["_tensor_keys"] = dataclasses.replace(self.tensor_keys, **overrides)
        self._keys_changed()
        return self

    def _keys_changed(self) -> None:
        """Hook: refresh ``in_keys`` / ``out_keys`` from :attr:`tensor_keys`."""
