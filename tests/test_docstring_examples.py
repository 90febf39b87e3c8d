"""Every docstring example in the package runs and prints what it says."""

import doctest
import importlib
import importlib.util
import pkgutil
from pathlib import Path

import pytest

import torchrl_hrl


def modules_with_examples() -> list[str]:
    """The package's modules whose source holds a ``>>>`` example, found by walking it."""
    names = []
    for info in pkgutil.walk_packages(torchrl_hrl.__path__, prefix="torchrl_hrl."):
        spec = importlib.util.find_spec(info.name)
        if spec.origin and ">>> " in Path(spec.origin).read_text():
            names.append(info.name)
    return sorted(names)


MODULES = modules_with_examples()


def test_examples_are_found_in_every_subpackage():
    for subpackage in ("envs", "compression", "options", "objectives", "data", "baselines", "experiment"):
        assert any(name.startswith(f"torchrl_hrl.{subpackage}.") for name in MODULES), subpackage


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples_run(name):
    # globs={}: each example runs as if pasted into a fresh interpreter, without the module's names
    results = doctest.testmod(importlib.import_module(name), globs={})
    assert results.attempted > 0 and results.failed == 0
