"""The recipes as modules, loaded from their files (a recipe is a script, not a package module),
and their command lines run in the test process."""

from __future__ import annotations

import functools
import importlib.util
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

RECIPES = Path(__file__).resolve().parent.parent / "recipes"


def load_recipe(name: str) -> ModuleType:
    """``recipes/<name>.py`` as a module, without running its ``__main__`` block."""
    spec = importlib.util.spec_from_file_location(f"recipe_{name}", RECIPES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@functools.cache
def loaded_recipe(name: str) -> ModuleType:
    """``load_recipe(name)``, loaded once per test process."""
    return load_recipe(name)


@dataclass
class Finished:
    """How a recipe's command ended: its exit status and what it wrote to each stream."""

    returncode: int
    stdout: str
    stderr: str


def run_in_a_process(script: str, *args: object, timeout: float = 120) -> Finished:
    """``python recipes/<script> args...`` in a fresh interpreter."""
    result = subprocess.run(
        [sys.executable, str(RECIPES / script), *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )
    return Finished(result.returncode, result.stdout, result.stderr)
