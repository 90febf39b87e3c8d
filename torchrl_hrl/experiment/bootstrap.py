"""Percentile bootstrap intervals over seeds: every figure of docs/RESULTS.md that has an
interval has it from here (recipes/plot.py, recipes/transfer_table.py)."""

from __future__ import annotations

import numpy as np


def bootstrap_interval(values, statistic, *, resamples=10_000, seed=0, level=0.95):
    """Percentile bootstrap interval ``(low, high)`` of ``statistic`` (called as
    ``statistic(array, axis=...)``, e.g. ``np.mean``, ``np.median``) over the first axis of
    ``values``: the seeds, each a number or a row (a curve: one interval per column).

    Deterministic for a given ``seed``; the ``resamples`` are drawn at once and reduced in
    chunks. One value has the interval ``(value, value)``.

    >>> import numpy as np
    >>> from torchrl_hrl.experiment.bootstrap import bootstrap_interval
    >>> bootstrap_interval([3.0, 3.0, 3.0], np.mean)
    (3.0, 3.0)
    >>> bootstrap_interval([0.0, 10.0], np.mean)  # means 0, 5, 10 with odds 1/4, 1/2, 1/4
    (0.0, 10.0)
    """
    values = np.asarray(values, dtype=float)
    if len(values) == 0:
        raise ValueError("bootstrap_interval needs at least one value")
    if len(values) == 1:
        low = high = statistic(values, axis=0)
    else:
        index = np.random.default_rng(seed).integers(0, len(values), (resamples, len(values)))
        chunk = max(1, 2**21 // values.size)  # about 16 MiB of resampled values at a time
        stats = np.concatenate(
            [statistic(values[index[i : i + chunk]], axis=1) for i in range(0, resamples, chunk)]
        )
        tail = 50 * (1 - level)
        low, high = np.percentile(stats, [tail, 100 - tail], axis=0)
    return (float(low), float(high)) if np.ndim(low) == 0 else (low, high)
