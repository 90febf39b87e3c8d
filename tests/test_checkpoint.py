"""Checkpoint files and the csv log they are resumed with."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from torchrl_hrl.trainers import CheckpointError, load_checkpoint, save_checkpoint
from torchrl_hrl.trainers import checkpoint as checkpoint_module


def test_checkpoint_round_trip_and_identity_mismatch(tmp_path: Path):
    path = save_checkpoint({"identity": {"size": 8}, "value": torch.arange(3)}, tmp_path / "c.pt")
    state = load_checkpoint(path, expected={"size": 8})
    assert torch.equal(state["value"], torch.arange(3))
    with pytest.raises(
        CheckpointError, match=r"c\.pt: checkpoint has size=8 but this run has size=16"
    ):
        load_checkpoint(path, expected={"size": 16})


def test_corrupt_or_missing_checkpoint_gives_one_line_error(tmp_path: Path):
    path = tmp_path / "checkpoint.pt"
    with pytest.raises(CheckpointError, match="no checkpoint file"):
        load_checkpoint(path)
    path.write_bytes(b"not a checkpoint at all")
    with pytest.raises(CheckpointError) as error:
        load_checkpoint(path)
    assert "unreadable checkpoint" in str(error.value) and "\n" not in str(error.value)
    torch.save({"something": 1}, path)
    with pytest.raises(CheckpointError, match="not a torchrl-hrl checkpoint"):
        load_checkpoint(path)


def test_crash_while_saving_keeps_the_previous_checkpoint(tmp_path: Path, monkeypatch):
    path = save_checkpoint({"identity": {}, "generation": 1}, tmp_path / "checkpoint.pt")

    def crash(*args, **kwargs):
        raise KeyboardInterrupt("killed mid-save")

    monkeypatch.setattr(checkpoint_module.os, "replace", crash)
    with pytest.raises(KeyboardInterrupt):
        save_checkpoint({"identity": {}, "generation": 2}, path)
    assert load_checkpoint(path)["generation"] == 1
    assert list(tmp_path.iterdir()) == [path]  # no temporary file left behind


def test_csv_logger_truncates_rows_after_a_checkpoint(tmp_path: Path):
    from torchrl_hrl.trainers import LoggerConfig
    from torchrl_hrl.trainers.scalar_logger import ScalarLogger

    logger = ScalarLogger(LoggerConfig(backend="csv"), tmp_path)
    for step in (10, 20, 30):
        logger.log({"loss": step / 10}, step=step)
    logger.close()
    ScalarLogger(LoggerConfig(backend="csv"), tmp_path).truncate(step=20)
    assert (tmp_path / "logs" / "scalars" / "loss.csv").read_text().split() == ["10,1.0", "20,2.0"]
