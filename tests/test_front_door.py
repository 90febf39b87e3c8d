"""The front door: ``torchrl_hrl`` exports what a user composes, imports cheaply, and no
subpackage exports its internals."""

from __future__ import annotations

import importlib
import json
import subprocess
import sys

import pytest

import torchrl_hrl

SUBPACKAGES = (
    "torchrl_hrl.options",
    "torchrl_hrl.objectives",
    "torchrl_hrl.data",
    "torchrl_hrl.compression",
    "torchrl_hrl.baselines",
    "torchrl_hrl.envs",
    "torchrl_hrl.envs.kdt",
    "torchrl_hrl.envs.gym",
    "torchrl_hrl.experiment",
)
# helpers that the subpackages exported before issue 24: each lives on in its own module
KNOWN_INTERNALS = {
    "OptionNetwork",  # built by OptionWorkers
    "OptionStateKeys",  # the manager's key names: manager.tensor_keys
    "ResumeRule",
    "RunLock",
    "block_parts",
    "config_digest",
    "estimate_memory",
    "grid_distances",
    "make_prioritized_sampler",
    "prioritized_sampler_backend",
    "register_envs",  # runs when torchrl_hrl.envs.kdt is imported
    "remove_stale_temp_files",
    "resume_changes",
    "segment_returns",
    "start_cost_map",
    "steps_to_segment_end",
}
# the names issue 24 asks of the front door
WANTED = {
    "KeyDoorTreasureEnv",
    "RegionCompression",
    "ConnectedRegionCompression",
    "OptionRegistry",
    "TabularManager",
    "OptionWorkers",
    "WorkerConfig",
    "HierarchicalPolicy",
    "OptionDiscovery",
    "OptionTermination",
    "option_state_primer",
    "WorkerReward",
    "OptionSegmentRelabeler",
    "make_sil_buffer",
    "SILLoss",
    "RelabeledValueLoss",
    "make_worker_a2c_loss",
    "keys",
    "Trainer",
    "TrainConfig",
    "HRLUpdater",
}
# what `import torchrl_hrl` must not pull in: an optional env family, plotting, the fitted
# compressions' graph and clustering libraries, and the run machinery
HEAVY = ("minigrid", "matplotlib", "networkx", "sklearn", "hydra", "torchrl_hrl.experiment")


def test_the_front_door_exports_the_building_blocks():
    assert WANTED <= set(torchrl_hrl.__all__)
    assert len(torchrl_hrl.__all__) == len(set(torchrl_hrl.__all__))


@pytest.mark.parametrize("name", torchrl_hrl.__all__)
def test_every_front_door_name_imports(name):
    assert getattr(torchrl_hrl, name) is not None
    namespace: dict = {}
    exec(f"from torchrl_hrl import {name}", namespace)
    assert namespace[name] is getattr(torchrl_hrl, name)


def test_star_import_gives_every_name():
    namespace: dict = {}
    exec("from torchrl_hrl import *", namespace)
    assert set(torchrl_hrl.__all__) <= set(namespace)


def test_the_application_names_are_the_application_classes():
    from torchrl_hrl.experiment import HRLTrainer, TrainConfig
    from torchrl_hrl.learner import HRLUpdater

    # Trainer is HRLTrainer until the rename lands (then HRLTrainer is kept as its alias)
    assert torchrl_hrl.Trainer is getattr(
        importlib.import_module("torchrl_hrl.experiment.trainer"), "Trainer", HRLTrainer
    )
    assert torchrl_hrl.TrainConfig is TrainConfig
    assert torchrl_hrl.HRLUpdater is HRLUpdater


def test_an_unknown_name_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'Nope'"):
        torchrl_hrl.Nope  # noqa: B018


def _modules_after(statement: str) -> dict:
    """Which of HEAVY a fresh interpreter has imported after ``statement``."""
    code = (
        f"import json, sys\n{statement}\n"
        f"print(json.dumps({{m: m in sys.modules for m in {list(HEAVY)!r}}}))"
    )
    out = subprocess.run(
        [sys.executable, "-W", "ignore", "-c", code], capture_output=True, text=True, check=True
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_import_stays_cheap():
    # the method's names are imported eagerly, so this covers them all
    loaded = _modules_after("import torchrl_hrl")
    assert not any(loaded.values()), {m for m, yes in loaded.items() if yes}


@pytest.mark.parametrize("package", SUBPACKAGES)
def test_subpackages_export_no_internals(package):
    module = importlib.import_module(package)
    exported = module.__all__
    assert len(exported) == len(set(exported)), package
    private = [name for name in exported if name.startswith("_")]
    assert not private, private
    internal = sorted(KNOWN_INTERNALS & set(exported))
    assert not internal, internal
    for name in exported:
        assert getattr(module, name) is not None, f"{package}.{name}"
