"""MiniGrid: a state observation of any MiniGrid env, its layouts, doors and tasks, the batched
TorchRL env, the fewest-actions yardstick and the compression cut along its walls. Nothing is
imported here: ``minigrid`` costs a quarter second to import, so import the submodules."""
