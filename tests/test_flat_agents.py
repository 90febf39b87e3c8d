"""The flat baselines: their observation encoding, whole-episode returns, updaters, budgets and
runs through the same trainer as the hierarchy."""

from __future__ import annotations

import csv
import json
from dataclasses import replace
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict

from torchrl_hrl.baselines import DiscreteInput, EpisodeReturns, OneHotEncoder, discrete_input
from torchrl_hrl.envs.kdt import KeyDoorTreasureEnv
from torchrl_hrl.experiment import (
    BudgetConfig,
    CollectorConfig,
    FlatPPOConfig,
    FlatSILConfig,
    HRLAgentConfig,
    HRLTrainer,
    LossConfig,
    MiniGridEnvConfig,
    NonFiniteUpdateError,
    TrainConfig,
)
from torchrl_hrl.experiment.agents import agent_options
from torchrl_hrl.experiment.flat_build import make_flat_agent, make_flat_updater
from torchrl_hrl.experiment.resume_policy import ResumeRefusedError, resume_changes

QUIET = {"progress": False, "backend": "none"}


def flat_config(kind: str = "flat_ppo", **agent) -> TrainConfig:
    """The recipe's ``agent=<kind>``, with ``agent`` overrides."""
    config = TrainConfig(agent=replace(agent_options()[kind], **agent))
    config.logger.backend, config.logger.progress = "none", False
    return config


# ------------------------------------------------------------------------------ observations
def test_one_hot_encoder_gives_each_cell_and_stage_one_unit():
    encoder = OneHotEncoder([DiscreteInput((3, 4), has_component_dim=True), DiscreteInput((2,))])
    code = encoder(torch.tensor([[0, 0], [2, 3], [1, 2]]), torch.tensor([0, 1, 1]))
    assert code.shape == (3, 12 + 2)
    # row-major: cell (x, y) is unit 4 x + y; the stage follows the 12 cell units
    assert code[0].nonzero().flatten().tolist() == [0, 12]
    assert code[1].nonzero().flatten().tolist() == [11, 13]
    assert code[2].nonzero().flatten().tolist() == [6, 13]


def test_discrete_inputs_are_read_off_the_env_spec_and_bad_keys_are_named():
    spec = KeyDoorTreasureEnv(size=8, batch_size=(2,)).observation_spec
    assert discrete_input(spec, "position") == DiscreteInput((8, 8), has_component_dim=True)
    assert discrete_input(spec, "stage") == DiscreteInput((3,))
    with pytest.raises(ValueError, match="'cell' is not an observation"):
        discrete_input(spec, "cell")


def test_a_float_observation_is_refused_as_an_input():
    from torchrl.data import Composite, Unbounded

    spec = Composite(features=Unbounded(shape=(2, 3)), shape=(2,))
    with pytest.raises(ValueError, match="'features' is not a discrete observation"):
        discrete_input(spec, "features")


# --------------------------------------------------------------------------- episode returns
def returns_batch(reward, done, elapsed, action=None) -> TensorDict:
    reward = torch.tensor(reward, dtype=torch.float32)
    shape = reward.shape
    return TensorDict(
        {
            "action": torch.arange(shape.numel()).reshape(shape)
            if action is None
            else torch.tensor(action),
            "next": {
                "reward": reward[..., None],
                "done": torch.tensor(done)[..., None],
                "elapsed_steps": torch.tensor(elapsed),
            },
        },
        shape,
    )


def test_episode_returns_span_batches_and_restart_inside_one():
    returns = EpisodeReturns(["action"], gamma=0.5, max_steps=10)
    # grid 0: an episode of 4 steps over two batches, then one of 1 step; grid 1: no end yet
    first = returns_batch(
        [[1.0, 0.0], [0.0, 0.0]], [[False, False], [False, False]], [[1, 2], [1, 2]]
    )
    assert returns(first).shape == (0,)
    second = returns_batch(
        [[0.0, 2.0, 4.0], [0.0, 0.0, 0.0]],
        [[False, True, True], [False, False, False]],
        [[3, 4, 1], [3, 4, 5]],
        action=[[10, 11, 12], [20, 21, 22]],
    )
    out = returns(second)
    # the 4-step episode's actions in order, then the 1-step one (ended one step later)
    assert out["action"].tolist() == [0, 1, 10, 11, 12]
    # G = r + 0.5 G': rewards 1, 0, 0, 2 -> 1.25, 0.5, 1.0, 2.0; the last episode: 4
    assert out["sil_return"].squeeze(-1).tolist() == [1.25, 0.5, 1.0, 2.0, 4.0]


def test_episode_returns_refuse_an_episode_longer_than_max_steps():
    returns = EpisodeReturns(["action"], gamma=0.9, max_steps=2)
    with pytest.raises(ValueError, match="max_steps=2"):
        returns(returns_batch([[0.0, 0.0, 0.0]], [[False, False, False]], [[1, 2, 3]]))


def test_episode_returns_state_round_trips():
    returns = EpisodeReturns(["action"], gamma=0.5, max_steps=5)
    returns(returns_batch([[1.0, 1.0]], [[False, False]], [[1, 2]]))
    restored = EpisodeReturns(["action"], gamma=0.5, max_steps=5)
    restored.load_state_dict(returns.state_dict())
    end = returns_batch([[2.0]], [[True]], [[3]], action=[[7]])
    assert restored(end)["sil_return"].squeeze(-1).tolist() == [2.0, 2.0, 2.0]


# -------------------------------------------------------------------------------- updaters
def collected_batch(config: TrainConfig, steps: int = 8) -> TensorDict:
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from torchrl_hrl.experiment import make_env

    env = make_env(replace(config, env=replace(config.env, num_envs=4)))
    agent = make_flat_agent(config)
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        return env.rollout(steps, agent.actor, break_when_any_done=False), agent


@pytest.mark.parametrize("kind", ["flat_ppo", "flat_sil"])
def test_a_flat_update_moves_the_networks(kind: str):
    torch.manual_seed(0)
    config = flat_config(kind)
    batch, agent = collected_batch(config)
    updater = make_flat_updater(config, agent)
    before = [p.detach().clone() for p in agent.parameters()]
    figures = updater.learn(batch, episodes=0)
    assert any(not torch.equal(a, p) for a, p in zip(before, agent.parameters()))
    assert all(torch.isfinite(torch.tensor(v)) for v in figures.values())


def test_a_non_finite_flat_loss_is_refused_before_the_step():
    torch.manual_seed(0)
    config = flat_config("flat_ppo")
    batch, agent = collected_batch(config)
    updater = make_flat_updater(config, agent)
    batch["next", "reward"][0, 0] = float("nan")
    with pytest.raises(NonFiniteUpdateError, match="ppo update: loss is nan"):
        updater.learn(batch, episodes=0)
    # the minibatch with the nan was not stepped: every parameter is still finite
    assert all(bool(torch.isfinite(p).all()) for p in agent.parameters())


# ---------------------------------------------------------------------------------- config
@pytest.mark.parametrize(
    ("build", "key"),
    [
        (lambda: FlatPPOConfig(kind="dqn"), "agent.kind"),
        (lambda: FlatPPOConfig(clip_epsilon=1.5), "agent.clip_epsilon"),
        (lambda: BudgetConfig(env_steps=0), "budget.env_steps"),
        (lambda: TrainConfig(episodes=None), "episodes"),
        (
            lambda: TrainConfig(agent=FlatPPOConfig(), loss=LossConfig(lr=1e-3)),
            "loss.lr",
        ),
        (
            lambda: TrainConfig(agent=FlatSILConfig(), collector=CollectorConfig(kind="multisync")),
            "collector.kind",
        ),
    ],
)
def test_bad_flat_settings_name_their_key(build, key: str):
    with pytest.raises(ValueError, match=rf"^{key} "):
        build()


@pytest.mark.parametrize(
    ("kind", "settings"),
    [
        (HRLAgentConfig, {"lr": 1e-3}),
        (FlatPPOConfig, {"sil_updates": 2}),
        (FlatSILConfig, {"epochs": 2}),
    ],
)
def test_each_kind_has_only_its_own_fields(kind, settings: dict):
    # another kind's setting is no keyword of it (on the command line: "not a config key")
    with pytest.raises(TypeError, match=next(iter(settings))):
        kind(**settings)


def test_resume_may_raise_the_env_step_budget_but_not_lower_it_or_change_the_agent():
    from dataclasses import asdict

    old = asdict(replace(flat_config(), budget=BudgetConfig(env_steps=1000), episodes=None))
    raised = replace(flat_config(), budget=BudgetConfig(env_steps=2000), episodes=None)
    changes = resume_changes(old, asdict(raised), episode=5)
    assert changes == [{"episode": 5, "key": "budget.env_steps", "old": 1000, "new": 2000}]
    lowered = replace(raised, budget=BudgetConfig(env_steps=500))
    with pytest.raises(ResumeRefusedError, match="cannot lower budget.env_steps"):
        resume_changes(old, asdict(lowered), episode=5)
    other = replace(raised, agent=FlatSILConfig())
    with pytest.raises(ResumeRefusedError, match="agent.kind"):
        resume_changes(old, asdict(other), episode=5)


def test_a_checkpoint_config_from_before_the_agent_group_resumes_as_the_hierarchy():
    from dataclasses import asdict

    old = asdict(TrainConfig())
    del old["agent"], old["budget"]
    assert resume_changes(old, asdict(TrainConfig()), episode=3) == []


# ------------------------------------------------------------------------------------ runs
def run_flat(tmp_path: Path, kind: str, env_steps: int, **overrides) -> tuple[dict, list[dict]]:
    config = replace(
        flat_config(kind),
        episodes=None,
        budget=BudgetConfig(env_steps=env_steps),
        checkpoint_every=0,
        **overrides,
    )
    summary = HRLTrainer.from_config(config, tmp_path).train()
    with open(tmp_path / "episodes.csv") as handle:
        rows = list(csv.DictReader(handle))
    return summary, rows


def test_an_env_step_budget_ends_the_run_at_the_batch_that_reaches_it(tmp_path: Path):
    # 16 grids x 128 steps: 2048 frames a batch; 5000 is reached by the third batch
    summary, rows = run_flat(tmp_path, "flat_ppo", env_steps=5000)
    assert summary["env_steps"] == 3 * 2048
    steps = [int(r["env_steps"]) for r in rows]
    assert steps == sorted(steps) and 0 < steps[-1] <= 3 * 2048
    # the hierarchy's summary keys, every one
    hrl_keys = set(json.loads((tmp_path / "summary.json").read_text()))
    assert {"final100_solve_rate", "env_steps_to_solve", "options", "policy_params"} <= hrl_keys
    assert summary["options"] == 0


@pytest.mark.parametrize(("kind", "env_steps"), [("flat_ppo", 40_000), ("flat_sil", 12_000)])
def test_a_flat_agent_learns_key_door_treasure_8x8(tmp_path: Path, kind: str, env_steps: int):
    """Seed 0 solves the trailing 100 episodes within the budget (ppo at 27.6k env steps,
    sil at 8.8k, measured)."""
    summary, _ = run_flat(tmp_path, kind, env_steps=env_steps)
    assert summary["env_steps_to_solve"] is not None
    assert summary["final100_solve_rate"] == 1.0


@pytest.mark.parametrize("kind", ["flat_ppo", "flat_sil"])
def test_a_resumed_flat_run_ends_exactly_as_the_uninterrupted_one(tmp_path: Path, kind: str):
    # three PPO batches; for SIL 50 batches a third, so that episodes end in each part
    steps = 3 * 2048 if kind == "flat_ppo" else 3 * 80 * 50
    full, full_rows = run_flat(tmp_path / "full", kind, env_steps=steps)
    first = replace(flat_config(kind), episodes=None, budget=BudgetConfig(env_steps=steps // 3))
    HRLTrainer.from_config(first, tmp_path / "split").train()
    second = replace(first, budget=BudgetConfig(env_steps=steps), resume=str(tmp_path / "split"))
    resumed = HRLTrainer.from_config(second, tmp_path / "split").train()
    with open(tmp_path / "split" / "episodes.csv") as handle:
        split_rows = list(csv.DictReader(handle))
    drop = ("wall_s",)
    assert [{k: v for k, v in r.items() if k not in drop} for r in split_rows] == [
        {k: v for k, v in r.items() if k not in drop} for r in full_rows
    ]
    assert resumed["final100_steps"] == full["final100_steps"]


def test_a_budget_spent_before_any_episode_ends_still_writes_a_summary(tmp_path: Path):
    # 16 grids x 4 steps: no episode of 8x8 Key-Door-Treasure is 4 steps short
    config = flat_config("flat_ppo", steps_per_batch=4)
    config = replace(config, episodes=None, budget=BudgetConfig(env_steps=50))
    summary = HRLTrainer.from_config(config, tmp_path).train()
    rows = (tmp_path / "episodes.csv").read_text().splitlines()
    assert len(rows) == 1 and summary["episodes"] == 0 and summary["env_steps"] == 64
    assert summary["final100_solve_rate"] is None


def test_flat_agents_run_on_minigrid(tmp_path: Path):
    config = replace(
        flat_config("flat_ppo", steps_per_batch=16),
        env=MiniGridEnvConfig(id="MiniGrid-DoorKey-5x5-v0", num_envs=4),
        episodes=None,
        budget=BudgetConfig(env_steps=256),
    )
    agent = make_flat_agent(config)
    assert agent.input_keys == ["position", "direction", "stage"]
    summary = HRLTrainer.from_config(config, tmp_path).train()
    assert summary["env_steps"] == 256
