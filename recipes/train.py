"""Train the hierarchical agent on Key-Door-Treasure.

    python recipes/train.py                                   # 8x8, separate networks, seed 0
    python recipes/train.py env=kdt16 worker=multihead seed=3
    python recipes/train.py -m env=kdt8,kdt16 worker=separate,multihead seed=0,1,2,3,4
    python recipes/train.py resume=runs/kdt8-separate-seed0    # continue a killed run
    python recipes/train.py collector.kind=multisync collector.workers=2  # two env processes

Every run directory gets episodes.csv (one row per episode), summary.json, logs/ and
checkpoint.pt. Config groups: env, worker, manager, loss, replay, collector, logger (see
recipes/config_store.py; every field is documented in torchrl_hrl/trainers/config.py).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from torchrl_hrl.trainers import CheckpointError, HRLTrainer, TrainConfig

sys.path.insert(0, str(Path(__file__).parent))
from config_store import register_configs  # noqa: E402

register_configs()


@hydra.main(version_base="1.3", config_path="config", config_name="train")
def main(cfg: DictConfig) -> dict:
    try:
        config: TrainConfig = OmegaConf.to_object(cfg)
    except ValueError as error:
        # a bad value: stop before anything is built, naming the key
        print(f"config error: {error}", file=sys.stderr)
        sys.exit(2)
    torch.set_num_threads(1)
    run_dir = Path(config.resume) if config.resume else Path(HydraConfig.get().runtime.output_dir)
    try:
        trainer = HRLTrainer.from_config(config, run_dir)
    except CheckpointError as error:  # resume=<dir> with a missing, corrupt or other run's file
        print(f"checkpoint error: {error}", file=sys.stderr)
        sys.exit(2)
    summary = trainer.train()
    printed = {k: v for k, v in summary.items() if k != "config"}
    print(json.dumps(printed, indent=2))
    print(f"run directory: {run_dir}")
    return summary


if __name__ == "__main__":
    main()
