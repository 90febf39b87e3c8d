"""A run dimension through the learner: several independent runs (seeds) trained as one batch.

The runs' env rows sit side by side (``KeyDoorTreasureEnv.side_by_side``) and each run's
regions get ids of their own (:class:`RunCompression`), so the registry, the manager's table and
the workers' per-option layers hold every run's options apart, and each update is one batched
call for all runs: the losses are reduced per run (:meth:`RunLayout.run_means`), the gradients
clipped and Adam stepped per run (:class:`RunAdam`), replay drawn per run
(:class:`RunReplayBuffer`) and the manager's epsilon kept per run (``TabularManager(runs=...)``).
"""

from torchrl_hrl.runs.compression import RunCompression
from torchrl_hrl.runs.layout import RunLayout
from torchrl_hrl.runs.optim import RunAdam
from torchrl_hrl.runs.replay import RunReplayBuffer

__all__ = ["RunAdam", "RunCompression", "RunLayout", "RunReplayBuffer"]
