"""The acting side's exact state, which a checkpoint saves so that a resumed run continues the
running episodes instead of starting fresh ones: :class:`SingleCollectorState` for the
one-process ``Collector``, :class:`MultiSyncCollectorState` for a ``MultiSyncCollector`` whose
workers are :class:`WorkerCollector`\\ s."""

from __future__ import annotations

from typing import Protocol

import torch
from torchrl.collectors import BaseCollector, Collector, MultiSyncCollector
from torchrl.envs import EnvBase, TransformedEnv

__all__ = ["MultiSyncCollectorState", "RunningEnv", "SingleCollectorState", "WorkerCollector"]


class RunningEnv(Protocol):
    """An env that can save and restore its running episodes (e.g.
    :class:`~torchrl_hrl.envs.kdt.KeyDoorTreasureEnv`)."""

    def running_state(self) -> dict: ...

    def load_running_state(self, state: dict) -> None: ...


def running_env(env: EnvBase) -> RunningEnv | None:
    """The base env under ``env``'s transforms when it saves its running episodes, else
    ``None`` (MiniGrid and gymnasium envs do not)."""
    while isinstance(env, TransformedEnv):
        env = env.base_env
    if hasattr(env, "running_state") and hasattr(env, "load_running_state"):
        return env
    return None


class SingleCollectorState:
    """The acting side's exact state in a one-process ``Collector``: its running tensordict and
    the running state of its env (grids and random stream), so a resumed run continues its
    episodes. :meth:`of` builds it for a collector whose env can save its episodes."""

    def __init__(self, collector: Collector, env: RunningEnv) -> None:
        self.collector = collector
        self.env = env

    @classmethod
    def of(cls, collector: BaseCollector) -> SingleCollectorState | None:
        """The state of ``collector`` when it is a one-process ``Collector`` whose base env
        (under its transforms) saves its running episodes; ``None`` otherwise (a resumed run
        then starts fresh episodes)."""
        if not isinstance(collector, Collector):
            return None
        env = running_env(collector.env)
        return None if env is None else cls(collector, env)

    # torchrl 0.15.0's Collector keeps the tensordict the next step starts from (the running
    # episodes' observations and the policy's carried option state) in ``_carrier``, and no
    # public API reads or writes it: ``Collector.state_dict()`` saves the transforms', the
    # policy's and the frame counters' state and starts a fresh trajectory on load ("runtime
    # environment state is not generally serializable"). An exact resume needs it, so it is
    # read and updated in place here, and only here.
    def state_dict(self) -> dict:
        return {"carrier": self.collector._carrier.clone(), "dynamics": self.env.running_state()}

    def load_state_dict(self, state: dict) -> None:
        self.collector._carrier.update(state["carrier"])  # a worker's: nested dicts, as well
        self.env.load_running_state(state["dynamics"])


class WorkerCollector(Collector):
    """The collector inside each process of a ``MultiSyncCollector`` (its
    ``collector_class``) whose ``state_dict()`` is what continues its running episodes: the
    :class:`SingleCollectorState` of its env, and its process's torch random state, which its
    copy of the policy samples actions from. Over an env that cannot save its episodes it
    holds nothing (``{}``), and loading ``{}`` leaves it as it is.

    torchrl 0.15.0's worker loop answers the collector's ``state_dict()`` and
    ``load_state_dict()`` messages with these methods of the worker's collector, between two
    collected batches; it resets nothing on load. The stock ``Collector`` methods would send
    the policy's weights (the learner's checkpoint holds them, and the weight sync replaces
    them) and keep none of the episodes."""

    def state_dict(self) -> dict:
        acting = SingleCollectorState.of(self)
        if acting is None:
            return {}
        return {**acting.state_dict(), "torch_rng": torch.get_rng_state()}

    def load_state_dict(self, state: dict, **kwargs) -> None:
        acting = SingleCollectorState.of(self)
        if acting is None or not state:
            return
        acting.load_state_dict(state)
        torch.set_rng_state(state["torch_rng"])


class MultiSyncCollectorState:
    """The acting side's exact state in a ``MultiSyncCollector`` of :class:`WorkerCollector`\\ s:
    every worker's, gathered between two batches (when every worker waits for the next one).
    ``None`` when a worker's env cannot save its episodes: the resumed run then starts fresh
    ones. :meth:`of` builds it for such a collector.

    A ``MultiAsyncCollector`` has none: its workers collect their next batch while the learner
    learns, and torchrl's worker loop drops the batch it was collecting when a message arrives,
    so its running episodes cannot be read at a batch boundary."""

    def __init__(self, collector: MultiSyncCollector) -> None:
        self.collector = collector

    @classmethod
    def of(cls, collector: BaseCollector) -> MultiSyncCollectorState | None:
        """The state of ``collector`` when it is a ``MultiSyncCollector`` whose workers are
        :class:`WorkerCollector`\\ s; ``None`` otherwise."""
        if not isinstance(collector, MultiSyncCollector):
            return None
        return cls(collector) if collector.collector_class is WorkerCollector else None

    def state_dict(self) -> dict | None:
        state = self.collector.state_dict()
        workers = [state[f"worker{index}"] for index in range(self.collector.num_workers)]
        if not all(workers):
            return None
        return state

    def load_state_dict(self, state: dict) -> None:
        self.collector.load_state_dict(state)
