"""Shared set-up of the tests: one torch thread (the machine is small and shared), and the
``run_recipe`` fixture."""

import sys

import pytest
import torch
from recipe_modules import RECIPES, Finished, loaded_recipe

torch.set_num_threads(1)


@pytest.fixture
def run_recipe(capsys, monkeypatch):
    """Run ``recipes/<script>``'s ``main`` in this process with ``args`` as its command line.

    For the recipes whose ``main`` reads ``sys.argv`` with argparse (plot, evaluate,
    transfer_table), not the Hydra ones. In process, not in a fresh interpreter: an
    interpreter's start-up (torch, tensordict, matplotlib) costs about 4 s on the 2-core
    machine: the plot, evaluate and transfer-table tests took 171 s of the suite's CPU in fresh
    interpreters, 34 s in process. Each file keeps a test in a fresh interpreter
    (``recipe_modules.run_in_a_process``) for the real exit path.
    """

    def run(script: str, *args: object) -> Finished:
        monkeypatch.setattr(sys, "argv", [str(RECIPES / script), *map(str, args)])
        capsys.readouterr()
        returncode = 0
        try:
            loaded_recipe(script.removesuffix(".py")).main()
        except SystemExit as stop:
            returncode = stop.code if isinstance(stop.code, int) else int(stop.code is not None)
        out, err = capsys.readouterr()
        return Finished(returncode, out, err)

    return run
