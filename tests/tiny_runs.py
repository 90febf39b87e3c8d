"""Overrides that make a recipe run tiny (2 grids, 20-step episodes, no checkpoints between
batches), shared by the tests that start real sweeps."""

TINY = [
    "env.num_envs=2",
    "env.max_steps=20",
    "replay.batch_size=32",
    "logger.progress=false",
    "checkpoint_every=0",
]
