"""Writes the run directory ``tests/old_checkpoint/run`` with the code at hand: a run of
:func:`old_checkpoint_config`'s run killed after 9 episodes, past its checkpoint at 6.

It was run once with the code before checkpoint components had names (main at ``cb7389b``)::

    cd /tmp && PYTHONPATH=/work/main python /path/to/tests/old_checkpoint/make.py

so ``run/checkpoint.pt`` is in the layout of that code (``learner``, ``acting``, ``episodes``,
``counters``, ``torch_rng`` and the record entries; no hook components), and ``run/logs`` holds
the scalars logged after the checkpoint, which a resume must drop. ``whole_episodes.csv`` is
the ``episodes.csv`` of the same run uninterrupted. ``tests/test_trainer_hooks.py``
resumes it with today's code. Never run it again with newer code: the point is the old layout.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def old_checkpoint_config():
    """The run's config (``resume`` unset)."""
    from torchrl_hrl.experiment import EnvConfig, ReplayConfig, TrainConfig

    config = TrainConfig(
        episodes=16,
        checkpoint_every=6,
        env=EnvConfig(size=8, num_envs=4),
        replay=ReplayConfig(batch_size=32, capacity=256),
    )
    config.logger.progress = False
    config.worker.hidden = 4  # a checkpoint file of about 100 KB
    return config


def main() -> None:
    from torchrl_hrl.experiment import HRLTrainer

    config = old_checkpoint_config()
    run_dir = HERE / "run"
    shutil.rmtree(run_dir, ignore_errors=True)
    trainer = HRLTrainer.from_config(config, run_dir)
    process = trainer._process

    def process_then_die(batch, wall_s):
        rows = process(batch, wall_s)
        if trainer.episodes.count >= 9:  # past the checkpoint at 6 episodes, before the end
            raise KeyboardInterrupt("killed")
        return rows

    trainer._process = process_then_die
    try:
        trainer.train()
    except KeyboardInterrupt:
        pass
    trainer.collector.shutdown()
    whole_dir = HERE / "whole"
    shutil.rmtree(whole_dir, ignore_errors=True)
    HRLTrainer.from_config(config, whole_dir).train()
    shutil.copy(whole_dir / "episodes.csv", HERE / "whole_episodes.csv")
    shutil.rmtree(whole_dir)
    print(f"wrote {run_dir} and {HERE / 'whole_episodes.csv'}", file=sys.stderr)


if __name__ == "__main__":
    main()
