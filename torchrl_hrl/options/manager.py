"""The tabular manager: epsilon-greedy or count-based option choice and SMDP Q-learning over
(stage, region)."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from enum import StrEnum

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import Tensor
from torchrl.envs.utils import ExplorationType, exploration_type

from torchrl_hrl import keys
from torchrl_hrl.errors import check_finite, require_keys
from torchrl_hrl.keys import SetKeysMixin
from torchrl_hrl.options.registry import EXPLORATION, NAVIGATION, OptionRegistry


@dataclass
class OptionStateKeys:
    """Names of the option state a hierarchical policy carries from step to step (written by
    the manager, advanced in ``"next"`` by :class:`~torchrl_hrl.options.OptionTermination`)."""

    option: NestedKey = keys.OPTION
    option_start_region: NestedKey = keys.OPTION_START_REGION
    option_start_stage: NestedKey = keys.OPTION_START_STAGE
    option_steps: NestedKey = keys.OPTION_STEPS
    option_return: NestedKey = keys.OPTION_RETURN

    def names(self) -> list[NestedKey]:
        """The five keys, in field order."""
        return [getattr(self, field.name) for field in fields(OptionStateKeys)]


class Exploration(StrEnum):
    """How :class:`TabularManager` explores (``manager.exploration``)."""

    #: a random option with probability epsilon, epsilon on the clock of :class:`EpsilonSchedule`
    EPSILON = "epsilon"
    #: epsilon per manager state from that state's own decision count, and the least-tried
    #: option of the state when exploring (pseudo-counts over (state, option))
    COUNT = "count"


class EpsilonSchedule(StrEnum):
    """What epsilon decays over under :attr:`Exploration.EPSILON` (``manager.epsilon_schedule``):
    ``epsilon = max(epsilon_min, epsilon_init * epsilon_decay ** clock)``."""

    #: episodes finished (set by the trainer: :meth:`TabularManager.set_episodes`)
    EPISODES = "episodes"
    ENV_STEPS = "env_steps"  #: env steps learnt from (:meth:`TabularManager.count_env_steps`)
    DECISIONS = "decisions"  #: options completed and learnt from (:meth:`TabularManager.update`)


class MissingOptionStateError(KeyError):
    """The policy ran on a tensordict without the option state its env must provide."""

    def __str__(self) -> str:
        return str(self.args[0])


class TabularManager(SetKeysMixin, TensorDictModuleBase):
    """Chooses options over the task SMDP with a Q-table of shape ``[stages, regions, capacity]``.

    Where the previous option ended (``option_end``, root key after ``step_mdp``) or the episode
    starts (``is_init``) it picks a new option among those the registry makes available in
    ``(stage, region)``: uniformly at random with probability :attr:`epsilon`, else greedily with
    ties broken uniformly at random. Elsewhere the running option and its carried state are kept.

    How it explores is ``exploration`` (:class:`Exploration`):

    - ``"epsilon"``: ``epsilon = max(epsilon_min, epsilon_init * epsilon_decay ** clock)``, the
      clock being what ``epsilon_schedule`` names (:class:`EpsilonSchedule`): episodes finished
      (the thesis's schedule), env steps or decisions learnt from. Counted over episodes, the
      grids of a batch start their first episodes together at ``epsilon_init``, however many
      decisions they take; the other two clocks move as soon as anything is learnt.
    - ``"count"``: pseudo-counts ``N(s, o)`` of the decisions taken in each manager state ``s``.
      The state's epsilon is ``max(epsilon_min, epsilon_init * exp(-count_lambda * N(s)))``
      with ``N(s) = sum_o N(s, o)``: a state seldom met explores, one met often exploits, so a
      state first reached late in training (a new region, a new stage) is explored then. An
      exploring choice is an available option of the fewest decisions in ``s`` (ties
      uniformly at random), so every option of a state is tried before any is tried twice.

    The counts (and the Q-table) start at zero with every new manager, which is how a transfer
    run's new task starts unless it keeps the manager.

    Under a non-random exploration type (``set_exploration_type(ExplorationType.DETERMINISTIC)``
    and the like) it acts greedily and avoids exploration options unless nothing else is available.

    The Q-table, the ``episodes`` and ``env_steps`` clocks and the ``decision_counts`` are
    buffers, so they reach a collector's workers with the policy weights. A hand-built loop
    calls :meth:`set_episodes` (and :meth:`count_env_steps` for the env-step clock) before each
    :meth:`update`; :meth:`update` counts the decisions. The manager never registers
    options: every region has its exploration option from the start, and everything else is
    discovered on the learner (:class:`~torchrl_hrl.options.OptionDiscovery`).

    A tensordict without the option state (an env built without
    :func:`~torchrl_hrl.options.option_state_primer` and
    :class:`~torchrl_hrl.options.OptionTermination`) raises :class:`MissingOptionStateError`
    naming the missing keys.

    Args:
        registry (OptionRegistry): the options and their availability.

    Keyword Args:
        alpha (float): learning rate of :meth:`update`. Defaults to 0.1.
        gamma (float): discount of the manager's SMDP. Defaults to 0.9.
        epsilon_init (float): epsilon at episode 0. Defaults to 0.995.
        epsilon_decay (float): per-episode factor of epsilon. Defaults to 0.95.
        epsilon_min (float): floor of epsilon. Defaults to 0.005.
        reference_update (bool): reproduce the thesis code's update (bootstrap from the intended
            target region, no duration, stage before the option, no terminal); docs/METHOD.md §3.
            Defaults to ``False``.
        credit_exploration (bool): :meth:`completed_options` also credits what an exploration
            option achieved to the discovered option named by that outcome (see there).
            Defaults to ``True``, the recipe's ``manager.credit_exploration``; ``False`` is the
            thesis's update.
        exploration (Exploration or str): ``"epsilon"`` or ``"count"`` (above).
            Defaults to ``"epsilon"``.
        epsilon_schedule (EpsilonSchedule or str): the clock of ``"epsilon"`` exploration.
            Defaults to ``"episodes"``.
        count_lambda (float): the decay rate of ``"count"`` exploration's epsilon per decision
            taken in a state. Defaults to 0.02.
        runs (int): independent runs sharing the table, each owning an equal block of the
            regions (run ``r``: regions ``r * R .. (r + 1) * R - 1``, ``R = num_regions / runs``;
            :mod:`torchrl_hrl.runs`). The clocks of ``"epsilon"`` exploration are then one per
            run (``episodes`` and ``env_steps`` buffers of shape ``[runs]``; decisions counted
            over the run's regions), each row explores with its own run's epsilon, and it
            chooses (and a TD target maximises) over its own run's options only.
            Defaults to 1 (scalar clocks).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_hrl.options import OptionRegistry, TabularManager
        >>> registry = OptionRegistry(num_regions=4, capacity=16)
        >>> manager = TabularManager(registry)
        >>> td = TensorDict({
        ...     "stage": torch.zeros(2, dtype=torch.long), "region": torch.tensor([0, 3]),
        ...     "is_init": torch.ones(2, 1, dtype=torch.bool),
        ...     "option_end": torch.zeros(2, 1, dtype=torch.bool),
        ...     "option": torch.zeros(2, dtype=torch.long),
        ...     "option_start_region": torch.zeros(2, dtype=torch.long),
        ...     "option_start_stage": torch.zeros(2, dtype=torch.long),
        ...     "option_steps": torch.ones(2, dtype=torch.long),
        ...     "option_return": torch.ones(2)}, batch_size=[2])
        >>> manager(td)["option"]  # the exploration options of regions 0 and 3
        tensor([0, 3])
    """

    @dataclass
    class _AcceptedKeys(OptionStateKeys):
        """Keys read and written by :class:`TabularManager` (change with ``set_keys``): the
        option state of :class:`OptionStateKeys`, and ``stage``, ``region``, ``is_init``
        (torchrl's ``InitTracker``), ``option_end`` (``OptionTermination``), ``terminated``
        (the env's, read by :meth:`completed_options`)."""

        stage: NestedKey = keys.STAGE
        region: NestedKey = keys.REGION
        is_init: NestedKey = keys.IS_INIT
        option_end: NestedKey = keys.OPTION_END
        terminated: NestedKey = keys.TERMINATED
        event: NestedKey = keys.EVENT

    q_table: Tensor
    episodes: Tensor
    env_steps: Tensor
    decision_counts: Tensor

    def __init__(
        self,
        registry: OptionRegistry,
        *,
        alpha: float = 0.1,
        gamma: float = 0.9,
        epsilon_init: float = 0.995,
        epsilon_decay: float = 0.95,
        epsilon_min: float = 0.005,
        reference_update: bool = False,
        credit_exploration: bool = True,
        exploration: Exploration | str = Exploration.EPSILON,
        epsilon_schedule: EpsilonSchedule | str = EpsilonSchedule.EPISODES,
        count_lambda: float = 0.02,
        runs: int = 1,
    ) -> None:
        super().__init__()
        if runs < 1 or registry.num_regions % runs:
            raise ValueError(
                f"runs must be >= 1 and divide the registry's {registry.num_regions} regions, "
                f"got {runs}."
            )
        self.runs = runs
        for name, value in (
            ("alpha", alpha),
            ("gamma", gamma),
            ("epsilon_init", epsilon_init),
            ("epsilon_decay", epsilon_decay),
            ("epsilon_min", epsilon_min),
        ):
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must lie in [0, 1], got {value}.")
        if not (math.isfinite(count_lambda) and count_lambda >= 0.0):
            raise ValueError(f"count_lambda must be finite and >= 0, got {count_lambda}.")
        self.exploration = _member(Exploration, exploration, "exploration")
        self.epsilon_schedule = _member(EpsilonSchedule, epsilon_schedule, "epsilon_schedule")
        self.count_lambda = count_lambda
        self.registry = registry
        self.alpha = alpha
        self.gamma = gamma
        self.epsilon_init = epsilon_init
        self.epsilon_decay = epsilon_decay
        self.epsilon_min = epsilon_min
        self.reference_update = reference_update
        self.credit_exploration = credit_exploration
        self._keys_changed()
        # (the registry's start regions, their version, options): each run's options
        self._run_options_kept: tuple | None = None
        self.register_buffer(
            "q_table", torch.zeros(registry.num_stages, registry.num_regions, registry.capacity)
        )
        clock_shape = () if runs == 1 else (runs,)
        self.register_buffer("episodes", torch.zeros(clock_shape, dtype=torch.long))
        self.register_buffer("env_steps", torch.zeros(clock_shape, dtype=torch.long))
        self.register_buffer("decision_counts", torch.zeros_like(self.q_table, dtype=torch.long))

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs) -> None:
        # a state saved before the env-step clock and the counts existed: they start at zero
        for name in ("env_steps", "decision_counts"):
            state_dict.setdefault(prefix + name, torch.zeros_like(getattr(self, name)))
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def set_episodes(self, count: int | Tensor) -> None:
        """The episodes finished so far (with ``runs > 1``, per run), which drive
        :attr:`epsilon`. The counter is a buffer written in place, so a collector's workers get
        it with the policy weights; a hand-built loop sets it before each manager update."""
        self.episodes.copy_(torch.as_tensor(count, dtype=torch.long, device=self.episodes.device))

    def count_env_steps(self, steps: int | Tensor) -> None:
        """Adds ``steps`` env steps (with ``runs > 1``, per run) to the clock of
        ``epsilon_schedule="env_steps"`` (a buffer, written in place); the trainer calls it
        with every batch it learns from."""
        self.env_steps.add_(torch.as_tensor(steps, dtype=torch.long, device=self.env_steps.device))

    @property
    def epsilon(self) -> float:
        """Under ``"epsilon"`` exploration ``max(epsilon_min, epsilon_init * epsilon_decay **
        clock)``; under ``"count"`` the mean epsilon of the states decided in so far (the
        figure the progress bar and the logs show)."""
        if self.exploration is Exploration.COUNT:
            per_state = self.decision_counts.sum(-1)
            visited = per_state[per_state > 0]
            if not visited.numel():
                return max(self.epsilon_min, self.epsilon_init)
            return float(self._count_epsilon(visited).mean())
        if self.runs > 1:
            return float(self.run_epsilon().mean())
        clock = {
            EpsilonSchedule.EPISODES: self.episodes,
            EpsilonSchedule.ENV_STEPS: self.env_steps,
            EpsilonSchedule.DECISIONS: self.decision_counts.sum(),
        }[self.epsilon_schedule]
        return max(self.epsilon_min, self.epsilon_init * self.epsilon_decay ** int(clock))

    def run_epsilon(self) -> Tensor:
        """``"epsilon"`` exploration's epsilon of each run, ``[runs]`` (float64)."""
        if self.epsilon_schedule is EpsilonSchedule.DECISIONS:  # the table summed only here
            decisions = self.decision_counts.view(self.q_table.shape[0], self.runs, -1)
            clock = decisions.sum((0, 2))
        else:
            clock = {
                EpsilonSchedule.EPISODES: self.episodes,
                EpsilonSchedule.ENV_STEPS: self.env_steps,
            }[self.epsilon_schedule].reshape(self.runs)
        decay = torch.tensor(self.epsilon_decay, dtype=torch.float64, device=clock.device)
        return (self.epsilon_init * decay.pow(clock)).clamp_min(self.epsilon_min)

    def _count_epsilon(self, decisions: Tensor) -> Tensor:
        """The epsilon of manager states that have taken ``decisions`` decisions."""
        decayed = self.epsilon_init * torch.exp(-self.count_lambda * decisions.double())
        return decayed.clamp_min(self.epsilon_min)

    def _keys_changed(self) -> None:
        k = self.tensor_keys
        self.in_keys = [k.stage, k.region, k.is_init, k.option_end, *k.names()]
        self.out_keys = k.names()

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        k = self.tensor_keys
        is_init, option_end = tensordict.get(k.is_init, None), tensordict.get(k.option_end, None)
        if is_init is None or option_end is None:
            raise self._missing(tensordict)
        needs_option = (is_init | option_end).squeeze(-1)
        if not needs_option.any():
            return tensordict
        stage, region = tensordict.get(k.stage, None), tensordict.get(k.region, None)
        state = [tensordict.get(key, None) for key in self.out_keys]
        if stage is None or region is None or any(value is None for value in state):
            raise self._missing(tensordict)
        stage, region = stage[needs_option], region[needs_option]
        chosen = self._choose(stage, region)
        new_values = (chosen, region, stage, torch.zeros_like(stage), torch.zeros(stage.shape))
        for key, value, new_value in zip(self.out_keys, state, new_values):
            tensordict.set(key, value.masked_scatter(needs_option, new_value.to(value)))
        return tensordict

    def _missing(self, tensordict: TensorDictBase) -> MissingOptionStateError:
        present = set(tensordict.keys(include_nested=True))
        missing = [key for key in self.in_keys if key not in present]
        return MissingOptionStateError(
            f"TabularManager needs {missing} in its input tensordict. Build the env as "
            "TransformedEnv(env, Compose(<compression>, InitTracker(), "
            "option_state_primer(env.batch_size), OptionTermination())), e.g. with "
            "torchrl_hrl.experiment.make_env; docs/ARCHITECTURE.md shows the stack."
        )

    def _choose(self, stage: Tensor, region: Tensor) -> Tensor:
        """Epsilon-greedy (or greedy) options for a flat batch of manager states."""
        options = self._options_of(region)
        available = self._lookup(self.registry.available, stage, region, options)
        greedy = exploration_type() not in (None, ExplorationType.RANDOM)
        if greedy:
            # Exploration options act at random: never pick one when anything else is available.
            kind = self._lookup(self.registry.kind, None, None, options)
            trained = available & (kind != EXPLORATION)
            available = torch.where(trained.any(-1, keepdim=True), trained, available)
        q_values = self._lookup(self.q_table, stage, region, options)
        q_values = q_values.masked_fill(~available, float("-inf"))
        best = available & (q_values == q_values.amax(-1, keepdim=True))
        chosen = self._option_ids(_uniform_choice(best), options)
        if greedy:
            return chosen
        if self.exploration is Exploration.COUNT:
            counts = self._lookup(self.decision_counts, stage, region, options)
            fewest = counts.masked_fill(~available, torch.iinfo(counts.dtype).max)
            column = _uniform_choice(available & (fewest == fewest.amin(-1, keepdim=True)))
            random_option = self._option_ids(column, options)
            epsilon = self._count_epsilon(counts.sum(-1)).to(torch.get_default_dtype())
        else:
            random_option = self._option_ids(_uniform_choice(available), options)
            if self.runs == 1:
                epsilon = self.epsilon
            else:  # each row its own run's, the run read off the region's block
                epsilon = self.run_epsilon().to(torch.get_default_dtype())[self._run_of(region)]
        explore = torch.rand(stage.shape, device=stage.device) < epsilon
        return torch.where(explore, random_option, chosen)

    def _run_of(self, region: Tensor) -> Tensor:
        return region // (self.registry.num_regions // self.runs)

    def _options_of(self, region: Tensor) -> tuple[Tensor, Tensor] | None:
        """The options a row's manager state chooses among, those of its run: ``None`` for one
        run (every registered id, in order), else each row's ids ``[rows, widest run]`` and
        which entries pad a run with fewer options (``-1``, else the column)."""
        if self.runs == 1:
            return None
        ids, column = self._run_options()
        run = self._run_of(region)
        return ids[run], column[run]

    def _run_options(self) -> tuple[Tensor, Tensor]:
        """Each run's registered option ids in increasing order, ``[runs, widest run]`` (padded
        with id 0), and each entry's column, ``-1`` on the padding. Only a run's own options can
        be available in its regions, so choosing among them rather than among every run's ids
        costs rows x options per run, not rows x options of all runs (which grows with the
        square of the runs); kept while the registry's options stay the same."""
        registry = self.registry
        start = registry.start_region
        key = (start, start._version, registry.num_options)
        kept = self._run_options_kept
        if kept is None or kept[0] is not start or kept[1:3] != key[1:]:
            run = self._run_of(start[: registry.num_options])
            per_run = torch.bincount(run, minlength=self.runs)
            ids = torch.sort(run, stable=True).indices  # by run, increasing within a run
            column = torch.arange(ids.numel(), device=ids.device)
            column = column - (torch.cumsum(per_run, 0) - per_run)[run[ids]]
            width = int(per_run.max())
            table = torch.zeros(self.runs, width, dtype=torch.long, device=ids.device)
            table[run[ids], column] = ids
            columns = torch.arange(width, device=ids.device).expand(self.runs, width)
            columns = columns.masked_fill(columns >= per_run.unsqueeze(-1), -1)
            kept = self._run_options_kept = (*key, table, columns)
        return kept[3], kept[4]

    def _lookup(
        self,
        table: Tensor,
        stage: Tensor | None,
        region: Tensor | None,
        options: tuple[Tensor, Tensor] | None,
    ) -> Tensor:
        """``table[stage, region, o]`` (or ``table[o]`` of a table per option) over each row's
        options (:meth:`_options_of`), ``[rows, options]``; padding reads as ``False``/0."""
        if options is None:
            columns = slice(None, self.registry.num_options)
            return table[columns] if stage is None else table[stage, region, columns]
        ids, column = options
        if stage is not None:  # one flat index: a third of what indexing by three costs
            _, regions, width = table.shape
            ids = ids + ((stage * regions + region) * width).unsqueeze(-1)
        return table.take(ids).masked_fill(column < 0, 0)

    @staticmethod
    def _option_ids(column: Tensor, options: tuple[Tensor, Tensor] | None) -> Tensor:
        """The option ids of columns chosen from :meth:`_lookup`'s rows."""
        if options is None:
            return column
        return options[0].gather(-1, column.unsqueeze(-1)).squeeze(-1)

    def update(
        self,
        *,
        stage: Tensor,
        region: Tensor,
        option: Tensor,
        option_return: Tensor,
        duration: Tensor,
        next_stage: Tensor,
        next_region: Tensor,
        terminal: Tensor,
        decided: Tensor | None = None,
    ) -> Tensor:
        """One SMDP Q-learning step on a batch of completed options; returns their TD errors.

        ``decided`` marks the rows that were the manager's own decisions, which
        ``decision_counts`` counts (the rows of exploration credit are not; all rows when
        ``None``).

        ``Q[s, o] += alpha * (R + gamma**k * max_{o' available in s'} Q[s', o'] * (1 - terminal)
        - Q[s, o])`` with ``s = (stage, region)`` where the option started, ``R`` its discounted
        return, ``k`` its duration and ``s' = (next_stage, next_region)`` the state it reached.
        Several entries for the same ``(s, o)`` in one batch apply the mean of their TD errors,
        so the result does not depend on the order of the batch.

        Raises :class:`~torchrl_hrl.errors.NonFiniteUpdateError` naming the option return, TD
        error or Q-value that is not finite, with the table left as it was: one inf reward
        would otherwise spread nan through it.
        """
        if self.reference_update:
            is_navigation = self.registry.kind[option] == NAVIGATION
            next_region = torch.where(is_navigation, self.registry.target[option], next_region)
            next_stage = stage
            duration = torch.ones_like(duration)
            terminal = torch.zeros_like(terminal)
        # the maximum is over the options of the next state's run (registered ones only)
        options = self._options_of(next_region)
        next_available = self._lookup(self.registry.available, next_stage, next_region, options)
        next_q = self._lookup(self.q_table, next_stage, next_region, options)
        next_q = next_q.masked_fill(~next_available, float("-inf"))
        next_value = next_q.amax(-1).masked_fill(~next_available.any(-1), 0.0)
        target = option_return + self.gamma**duration * next_value * (~terminal)
        q_flat = self.q_table.view(-1)
        index = (stage * self.registry.num_regions + region) * self.registry.capacity + option
        td_error = target - q_flat[index]
        # only the entries this batch updates, each once: the table is regions x capacity (a
        # batched group's grows with the square of its runs), the batch the options that ended
        entries, entry = torch.unique(index, return_inverse=True)
        error_sum = td_error.new_zeros(entries.shape).index_add_(0, entry, td_error)
        count = td_error.new_zeros(entries.shape).index_add_(0, entry, torch.ones_like(td_error))
        step = self.alpha * error_sum / count
        check_finite(
            "manager update",
            ("option return", option_return),
            ("TD error", td_error),
            ("Q-value", q_flat[index] + step[entry]),
        )
        q_flat.index_add_(0, entries, step)
        counted = index if decided is None else index[decided]
        self.decision_counts.view(-1).index_add_(0, counted, torch.ones_like(counted))
        return td_error

    def completed_options(self, batch: TensorDictBase) -> TensorDict:
        """The options that ended in a collector batch, as keyword arguments of :meth:`update`.

        Reads the transitions where ``("next", option_end)`` is set; the terminal flag is the
        env's ``("next", terminated)`` (no bootstrap after the goal; truncation bootstraps).
        Typical use: ``manager.update(**manager.completed_options(batch))``. A batch without
        one of these keys raises :class:`~torchrl_hrl.errors.MissingKeysError` naming it.

        With ``credit_exploration`` an exploration option that caused a task event, or left its
        region, also counts as a run of the discovered option that names that outcome (the task
        option ``(region, event)``, else the navigation option to the region entered) when that
        option is available where the exploration started: one more row, same return, duration
        and next state. Without it a random walk that stumbles on a sub-goal raises only the
        exploration option's value; the manager then keeps choosing the random walk, and the
        task option, rarely run, never gets the experience that would train its worker.
        """
        k = self.tensor_keys
        names = [k.option_end, k.option_start_stage, k.option_start_region, k.option]
        names += [k.option_return, k.option_steps, k.stage, k.region, k.terminated, k.event]
        if not self.credit_exploration:
            names.pop()  # the event is read only to credit exploration
        values = require_keys(
            batch,
            [("next", *_as_tuple(name)) for name in names],
            "TabularManager.completed_options",
            keys.WHERE_KEYS_COME_FROM,
        )
        ended = values[0].squeeze(-1)
        start_stage, start_region, option, option_return, steps, stage, region = values[1:8]
        completed = TensorDict(
            {
                "stage": start_stage[ended],
                "region": start_region[ended],
                "option": option[ended],
                "option_return": option_return[ended],
                "duration": steps[ended],
                "next_stage": stage[ended],
                "next_region": region[ended],
                "terminal": values[8].squeeze(-1)[ended],
                "decided": ended[ended],  # every row a decision (exploration credit's are not)
            },
            batch_size=[int(ended.sum())],
        )
        if not self.credit_exploration:
            return completed
        return self._with_exploration_credit(completed, values[9][ended])

    def _with_exploration_credit(self, completed: TensorDict, event: Tensor) -> TensorDict:
        registry = self.registry
        region, next_region = completed["region"], completed["next_region"]
        explored = registry.kind[completed["option"]] == EXPLORATION
        task = registry.task_id(region, event.clamp(0, registry.num_events))
        navigation = registry.navigation_id(region, next_region)
        credited = torch.where(event > 0, task, torch.where(next_region != region, navigation, -1))
        valid = explored & (credited >= 0)
        valid &= registry.available[completed["stage"], region, credited.clamp_min(0)]
        copies = completed[valid]
        copies.set("option", credited[valid])
        copies.set("decided", torch.zeros_like(copies["decided"]))
        return torch.cat([completed, copies])


def _as_tuple(key: NestedKey) -> tuple[str, ...]:
    return (key,) if isinstance(key, str) else tuple(key)


def _member(enum: type[StrEnum], value: str, name: str) -> StrEnum:
    """``enum(value)``, or a ``ValueError`` naming ``name`` and the allowed values."""
    try:
        return enum(value)
    except ValueError:
        allowed = [member.value for member in enum]
        raise ValueError(f"{name} must be one of {allowed}, got {value!r}.") from None


def _uniform_choice(mask: Tensor) -> Tensor:
    """Index of a uniformly random true entry along the last dim of ``mask`` (any row non-empty)."""
    scores = torch.rand(mask.shape, device=mask.device).masked_fill(~mask, -1.0)
    return scores.argmax(-1)
