"""Resume honours a change or refuses it: every field classed, continuable changes applied."""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import pytest
import tiny_runs

from torchrl_hrl.experiment import HRLTrainer, TrainConfig
from torchrl_hrl.experiment.resume_policy import (
    RESUME_RULES,
    ResumeRefusedError,
    ResumeRule,
    field_names,
    resume_changes,
    rule_of,
)


def tiny_config(**overrides) -> TrainConfig:
    return tiny_runs.tiny_config(**({"episodes": 8, "checkpoint_every": 0} | overrides))


def test_every_config_field_has_a_rule_and_every_rule_a_field():
    names = field_names()
    assert "loss.lr" in names and "env.slip" in names and "episodes" in names
    for name in names:
        assert isinstance(rule_of(name), ResumeRule)
    groups = {name.split(".")[0] for name in names}
    assert set(RESUME_RULES) <= set(names) | groups


def changed(**dotted) -> dict:
    config = asdict(tiny_config())
    for name, value in dotted.items():
        group, _, leaf = name.partition("__")
        if leaf:
            config[group][leaf] = value
        else:
            config[group] = value
    return config


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"env__slip": 0.3}, "env.slip .* part of what the run is"),
        ({"env__max_steps": 100}, "env.max_steps"),
        ({"env__layout": "per_episode"}, "env.layout"),
        ({"env__fixed_start": True}, "env.fixed_start"),
        ({"seed": 3}, "seed"),
        ({"worker__architecture": "multihead"}, "worker.architecture"),
        ({"replay__capacity": 50}, "replay.capacity .* saved state was built"),
        ({"collector__kind": "multisync"}, "collector.kind"),
        ({"device": "cuda"}, "device"),
        ({"episodes": 4}, "cannot lower episodes"),
    ],
)
def test_changes_a_resume_cannot_honour_are_refused(change: dict, message: str):
    with pytest.raises(ResumeRefusedError, match=message):
        resume_changes(asdict(tiny_config()), changed(**change), episode=5)


def test_continuable_changes_are_recorded_at_their_episode():
    new = changed(loss__lr=0.01, manager__gamma=0.5, episodes=20, resume="runs/x")
    changes = resume_changes(asdict(tiny_config()), new, episode=5)
    assert changes == [
        {"episode": 5, "key": "manager.gamma", "old": 0.9, "new": 0.5},
        {"episode": 5, "key": "loss.lr", "old": 7e-4, "new": 0.01},
        {"episode": 5, "key": "episodes", "old": 8, "new": 20},
    ]


def test_a_resumed_run_really_applies_and_records_its_changes(tmp_path: Path):
    HRLTrainer.from_config(tiny_config(), tmp_path).train()
    resumed_config = tiny_config(resume=str(tmp_path), episodes=12)
    resumed_config.loss.lr = 0.003
    resumed_config.replay.batch_size = 32
    resumed_config.replay.beta = 0.4
    trainer = HRLTrainer.from_config(resumed_config, tmp_path)
    updater = trainer.updater
    assert updater.optimizer.param_groups[0]["lr"] == 0.003
    assert updater.buffer.batch_size == 32 and updater.buffer.sample().batch_size[0] == 32
    assert updater.buffer.sampler.beta == 0.4
    summary = trainer.train()
    assert summary["episodes"] == 12
    keys = [(c["episode"], c["key"]) for c in summary["changes"]]
    assert keys == [
        (8, "loss.lr"),
        (8, "replay.batch_size"),
        (8, "replay.beta"),
        (8, "episodes"),
    ]
    written = json.loads((tmp_path / "summary.json").read_text())
    assert written["changes"] == summary["changes"]
    assert written["config"]["loss"]["lr"] == 0.003
