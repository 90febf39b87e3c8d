"""The recipes through Hydra: composition, bad configs, and a tiny train -> plot -> evaluate."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import forked_recipes
import pytest
from hydra import compose, initialize_config_dir
from hydra.errors import ConfigCompositionException
from omegaconf import OmegaConf

from torchrl_hrl.experiment import TrainConfig
from torchrl_hrl.experiment.cli.command_line import CONFIG_DIR
from torchrl_hrl.experiment.cli.config_store import register_configs
from torchrl_hrl.experiment.run_directory import write_manifest

RECIPES = Path(__file__).resolve().parent.parent / "recipes"

register_configs()
TINY = [
    "episodes=6",
    "env.num_envs=3",
    "replay.batch_size=32",
    "logger.progress=false",
    "checkpoint_every=0",
]


def composed(*overrides: str):
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose(config_name="train", overrides=list(overrides))


def test_collector_kind_and_workers_are_config_choices():
    config = OmegaConf.to_object(composed("collector.kind=multisync", "collector.workers=4"))
    assert (config.collector.kind, config.collector.workers) == ("multisync", 4)
    assert config.collector.discovery_steps == config.collector.steps_per_batch
    with pytest.raises(ValueError, match="collector.workers.*divide env.num_envs=16"):
        OmegaConf.to_object(composed("collector.kind=multisync", "collector.workers=3"))


def test_groups_compose_into_a_validated_train_config():
    config = OmegaConf.to_object(composed("env=kdt16", "worker=multihead", "seed=3"))
    assert isinstance(config, TrainConfig)
    assert (config.env.size, config.worker.architecture, config.seed) == (16, "multihead", 3)
    assert OmegaConf.to_object(composed("env.size=12", "env.region_size=3")).env.size == 12
    # the tiling takes ragged blocks; the connected parts need whole ones
    ragged = ("env.size=10", "env.region_size=4", "env.compression=tiles")
    assert OmegaConf.to_object(composed(*ragged)).env.region_size == 4


@pytest.mark.parametrize(
    ("override", "key"),
    [
        ("env.region_size=3", "env.region_size"),
        ("loss.lr=-0.001", "loss.lr"),
        ("worker.architecture=transformer", "architecture"),
        ("manager.epsilon_decay=1.5", "manager.epsilon_decay"),
        ("collector.kind=threads", "collector.kind"),
        ("collector.workers=0", "collector.workers"),
        ("collector.steps_per_discovery=3", "collector.steps_per_discovery"),
    ],
)
def test_bad_values_stop_before_training_naming_the_key(override: str, key: str):
    with pytest.raises(ValueError, match=key):
        OmegaConf.to_object(composed(override))


@pytest.mark.parametrize("override", ["env.sizee=8", "lr=0.1", "worker=transformer"])
def test_misspelt_keys_and_unknown_groups_are_refused(override: str):
    with pytest.raises(ConfigCompositionException):
        composed(override)


def run_recipe(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, *args], capture_output=True, text=True, timeout=300, check=False
    )


def test_train_plot_evaluate_end_to_end(tmp_path: Path):
    run_dir = tmp_path / "run"
    train = run_recipe(str(RECIPES / "train.py"), *TINY, f"hydra.run.dir={run_dir}")
    assert train.returncode == 0, train.stderr[-2000:]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["episodes"] == 6
    assert '"final100_reward"' in train.stdout

    plot = run_recipe(str(RECIPES / "plot.py"), str(tmp_path), "--out", str(tmp_path / "plots"))
    assert plot.returncode == 0, plot.stderr[-2000:]
    for name in ("reward_8x8.png", "steps_8x8.png", "results.md"):
        assert (tmp_path / "plots" / name).stat().st_size > 0
    assert "| 8x8 | separate | 1 |" in (tmp_path / "plots" / "results.md").read_text()

    evaluate = run_recipe(
        str(RECIPES / "evaluate.py"),
        str(run_dir),
        "--episodes",
        "2",
        "--gif",
        str(tmp_path / "rollout.gif"),
        "--png",
        str(tmp_path / "rollout.png"),
    )
    assert evaluate.returncode == 0, evaluate.stderr[-2000:]
    assert "greedy: " in evaluate.stdout and "step 1, option" in evaluate.stdout
    assert (tmp_path / "rollout.gif").read_bytes()[:3] == b"GIF"
    assert (tmp_path / "rollout.png").read_bytes()[:4] == b"\x89PNG"


def test_train_recipe_reports_a_bad_value_and_exits_2(tmp_path: Path):
    result = forked_recipes.run(
        "train.py", "env.region_size=3", f"hydra.run.dir={tmp_path}", cwd=tmp_path
    )
    assert result.returncode == 2
    assert "config error: env.region_size must divide env.size=8" in result.stderr
    assert not (tmp_path / "checkpoint.pt").exists()


def test_train_recipe_refuses_a_corrupt_checkpoint_in_one_line(tmp_path: Path):
    write_manifest(tmp_path)  # a run's directory, whose checkpoint is damaged
    (tmp_path / "checkpoint.pt").write_bytes(b"\x00 truncated")
    result = forked_recipes.run("train.py", f"resume={tmp_path}", *TINY, cwd=tmp_path)
    assert result.returncode == 2
    message = result.stderr.strip().splitlines()[-1]
    assert message.startswith(f"checkpoint error: {tmp_path / 'checkpoint.pt'}: unreadable")


def test_agent_options_compose_the_flat_baselines_and_their_settings():
    ppo = OmegaConf.to_object(composed("agent=flat_ppo", "agent.lr=1e-3"))
    assert (ppo.agent.kind, ppo.agent.lr, ppo.agent.steps_per_batch) == ("flat_ppo", 1e-3, 128)
    sil = OmegaConf.to_object(composed("agent=flat_sil"))
    assert (sil.agent.kind, sil.agent.lr, sil.agent.steps_per_batch) == ("flat_sil", 7e-4, 5)
    budget = OmegaConf.to_object(composed("episodes=null", "budget.env_steps=5000"))
    assert (budget.episodes, budget.budget.env_steps) == (None, 5000)
    assert OmegaConf.to_object(composed("env=kdt32")).env.size == 32
    with pytest.raises(ValueError, match="loss.entropy_coeff is not read with agent.kind"):
        OmegaConf.to_object(composed("agent=flat_sil", "loss.entropy_coeff=0.1"))


def test_a_flat_run_is_named_for_its_agent_and_plots_beside_the_hierarchy(tmp_path: Path):
    flat = ["env.num_envs=3", "logger.progress=false", "episodes=null", "budget.env_steps=600"]
    flat.append("agent.steps_per_batch=50")
    train = forked_recipes.run("train.py", "agent=flat_ppo", *flat, cwd=tmp_path)
    assert train.returncode == 0, train.stderr[-2000:]
    (run,) = (tmp_path / "runs").iterdir()
    assert run.name.startswith("kdt8-flat_ppo-seed0-")
    hrl = forked_recipes.run("train.py", *TINY, f"hydra.run.dir={tmp_path}/runs/hrl", cwd=tmp_path)
    assert hrl.returncode == 0, hrl.stderr[-2000:]
    plot = forked_recipes.run("plot.py", tmp_path / "runs", cwd=tmp_path)
    assert plot.returncode == 0, plot.stderr[-2000:]
    table = (tmp_path / "runs" / "results.md").read_text()
    assert "| 8x8 | separate |" in table and "| 8x8 | flat_ppo |" in table
    evaluate = forked_recipes.run("evaluate.py", run, cwd=tmp_path)
    assert evaluate.returncode == 2
    assert "is a flat baseline (agent.kind=flat_ppo)" in evaluate.stderr
