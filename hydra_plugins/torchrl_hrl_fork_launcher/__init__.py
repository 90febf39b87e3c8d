"""torchrl-hrl's Hydra launcher: ``hydra/launcher=fork`` (fork_launcher.py)."""
