"""A checkpoint names no code: evaluation and resume import a module its config names only when
the user names the same, and no load in the package unpickles code, whatever
``TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD`` says."""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import asdict
from pathlib import Path

import pytest
import tiny_runs
import torch

from torchrl_hrl.data.prioritized_sampler import TorchPrioritizedSampler
from torchrl_hrl.envs.gym.config import GymEnvConfig
from torchrl_hrl.experiment import CheckpointError, HRLTrainer, save_checkpoint
from torchrl_hrl.experiment.evaluation import evaluate
from torchrl_hrl.experiment.resume_policy import ResumeRefusedError

RECIPES = Path(__file__).resolve().parent.parent / "recipes"


@pytest.fixture
def probe(tmp_path: Path, monkeypatch) -> Path:
    """A module ``named_code_probe`` on the path whose import creates the returned marker."""
    marker = tmp_path / "imported"
    (tmp_path / "named_code_probe.py").write_text(
        f"open({str(marker)!r}, 'w').close()\ndef make(): raise SystemExit(99)\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "named_code_probe", raising=False)
    return marker


def run_naming(run_dir: Path, compression: str) -> Path:
    """A run directory whose (validly signed) checkpoint names ``compression`` as a gym run's."""
    config = asdict(tiny_runs.tiny_config())
    del config["env"]["map"]  # a Key-Door-Treasure field, which the gym family has not
    config["env"] |= {"name": "gym", "id": "CartPole-v1", "compression": compression}
    run_dir.mkdir()
    save_checkpoint(
        {"config": config, "episodes": {"rows": []}, "learner": {}}, run_dir / "checkpoint.pt"
    )
    return run_dir


@pytest.mark.parametrize(
    ("allowed", "said"),
    [({}, "does not name it"), ({"env.compression": "other:make"}, "names other:make")],
)
def test_evaluate_imports_no_module_the_user_did_not_name(tmp_path, probe, allowed, said):
    run_dir = run_naming(tmp_path / "run", "named_code_probe:make")
    with pytest.raises(CheckpointError) as error:
        evaluate(run_dir, episodes=1, allowed_code=allowed)
    assert str(error.value) == (
        f"{run_dir / 'checkpoint.pt'}: the checkpoint's env.compression=named_code_probe:make "
        f"names code to import and the command line {said}; name the same env.compression to "
        "trust it"
    )
    assert not probe.exists()


def test_evaluate_imports_the_module_the_user_named(tmp_path, probe):
    run_dir = run_naming(tmp_path / "run", "named_code_probe:make")
    with pytest.raises(SystemExit, match="99"):  # the probe's function ran: it was trusted
        evaluate(run_dir, episodes=1, allowed_code={"env.compression": "named_code_probe:make"})
    assert probe.exists()


def python_path() -> list[str]:
    """The entries of this process's ``PYTHONPATH``, for a child that must import the same."""
    return [entry for entry in os.environ.get("PYTHONPATH", "").split(os.pathsep) if entry]


def test_the_evaluate_recipe_refuses_code_named_by_a_checkpoint_in_one_line(tmp_path, probe):
    run_dir = run_naming(tmp_path / "run", "named_code_probe:make")
    result = subprocess.run(
        [sys.executable, str(RECIPES / "evaluate.py"), str(run_dir), "--quiet"],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
        env=os.environ | {"PYTHONPATH": os.pathsep.join([str(tmp_path), *python_path()])},
    )
    assert result.returncode == 2, result.stderr
    assert result.stderr.strip().splitlines() == [
        f"checkpoint error: {run_dir / 'checkpoint.pt'}: the checkpoint's "
        "env.compression=named_code_probe:make names code to import and the command line does "
        "not name it; name the same env.compression to trust it"
    ]
    assert not probe.exists()


def test_resume_builds_only_what_the_command_line_names(tmp_path, probe):
    run_dir = run_naming(tmp_path / "run", "named_code_probe:make")
    env = GymEnvConfig(id="CartPole-v1", compression="other:make", num_envs=4)
    config = tiny_runs.tiny_config(env=env, resume=str(run_dir))
    with pytest.raises(ResumeRefusedError, match=r"^resume cannot change env.compression \("):
        HRLTrainer.from_config(config, run_dir)
    assert not probe.exists()


class WritesAMarker:
    """Unpickling it creates ``marker``: what no load may do."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (open, (str(self.marker), "w"))


def test_the_sampler_loads_no_pickled_code_whatever_the_environment_says(tmp_path, monkeypatch):
    monkeypatch.setenv("TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD", "1")
    marker = tmp_path / "code-ran"
    torch.save({"weights": WritesAMarker(marker)}, tmp_path / "prioritized_sampler.pt")
    with pytest.raises(Exception, match="Weights only load failed"):
        TorchPrioritizedSampler(4, alpha=0.6, beta=0.1).loads(tmp_path)
    assert not marker.exists()
