"""TorchRL components for hierarchical RL with options over a state compression."""

from torchrl_hrl.envs import kdt  # noqa: F401  (registers the gymnasium environments)

__version__ = "0.1.0"
