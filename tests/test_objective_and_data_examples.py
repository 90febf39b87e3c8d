"""The docstring examples of torchrl_hrl.objectives and torchrl_hrl.data run and pass."""

import doctest

import pytest

import torchrl_hrl.data.option_relabeling
import torchrl_hrl.data.prioritized_sampler
import torchrl_hrl.data.segments
import torchrl_hrl.data.sil_buffer
import torchrl_hrl.objectives.relabeled_value
import torchrl_hrl.objectives.sil
import torchrl_hrl.objectives.worker_a2c

MODULES = [
    torchrl_hrl.objectives.sil,
    torchrl_hrl.objectives.relabeled_value,
    torchrl_hrl.objectives.worker_a2c,
    torchrl_hrl.data.prioritized_sampler,
    torchrl_hrl.data.sil_buffer,
    torchrl_hrl.data.segments,
    torchrl_hrl.data.option_relabeling,
]


@pytest.mark.parametrize("module", MODULES, ids=lambda module: module.__name__)
def test_docstring_examples_run(module):
    results = doctest.testmod(module)
    assert results.attempted > 0 and results.failed == 0
