"""Shared set-up of the tests: one torch thread (the machine is small and shared)."""

import torch

torch.set_num_threads(1)
