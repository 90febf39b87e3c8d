"""A batched seed group: the runs of several seeds trained as one batch through one learner
(:mod:`torchrl_hrl.runs`), each run filed as a run of its own.

``recipes/train.py seeds=[...] seed_group=batched`` trains them. The group's directory holds,
as an in-turn group's (:mod:`~torchrl_hrl.experiment.seed_group`), ``seed<k>/episodes.csv`` and
``seed<k>/summary.json`` per seed, ``group_run.json`` and ``group.json``. The trainer's
checkpoint is the group's, ``checkpoint.pt`` in the group's directory (one learner holds every
run), and a stopped group resumes as a group; each run's ``seed<k>/checkpoint.pt`` holds its
agent as the run alone's (written when it finishes), which ``recipes/evaluate.py`` reads and a
resume of that run alone refuses.

What it batches: the hierarchy (``agent=hrl``, both worker architectures; a multihead trunk per
region, not one for all runs) on Key-Door-Treasure's drawn worlds (each run its seed's), with
the one-process collector. Everything else is refused in one line. Each run's episodes follow
its own budget; the group steps until every run has its episodes, the runs that finished
first stepping on unlogged. A run learns from every batch up to the one its last episode ends
in, as its run alone does, and from none after: its rows are then neither discovered from, nor
fed to the manager, nor relabelled, so the run stays as it was filed. A run's ``wall_s`` is
the group's wall time when that run finished: the runs share it.

The runs are independent (nothing one learns is read by another) but share torch's random
stream, so a seed's run in a group is not its run alone, episode for episode: it is a run of
the same distribution, which docs/BENCHMARKS.md ("Seeds in one process") compares with the
runs alone. A group of one seed is trained as a run alone.
"""

from __future__ import annotations

import json
from dataclasses import asdict, replace
from pathlib import Path

import torch

from torchrl_hrl.envs.kdt import KeyDoorTreasureEnv
from torchrl_hrl.envs.kdt.config import KDTEnvConfig
from torchrl_hrl.experiment.acting_state import SingleCollectorState
from torchrl_hrl.experiment.agents.hrl import HRLAgentConfig
from torchrl_hrl.experiment.build import (
    make_agent,
    make_base_env,
    make_collector,
    make_compression,
    make_env,
    make_losses,
    make_relabeler,
    most_task_reward,
    task_shape,
)
from torchrl_hrl.experiment.checkpoint import (
    CHECKPOINT_NAME,
    RUN_OF_A_GROUP,
    load_checkpoint,
    remove_stale_temp_files,
    save_checkpoint,
)
from torchrl_hrl.experiment.config import TrainConfig
from torchrl_hrl.experiment.episodes import EpisodeLog, ended_episodes
from torchrl_hrl.experiment.hooks import Checkpointer, EpisodeCSV
from torchrl_hrl.experiment.seed_group import seed_dir
from torchrl_hrl.experiment.summary import summarise
from torchrl_hrl.experiment.trainer import EPISODES_CSV, SUMMARY_JSON, Trainer
from torchrl_hrl.experiment.warmup import needs_warm_up
from torchrl_hrl.learner import Agent
from torchrl_hrl.runs import RunAdam, RunCompression, RunLayout, RunReplayBuffer
from torchrl_hrl.runs.run_agent import copy_run_agent
from torchrl_hrl.runs.updater import RunUpdater, option_row_runs


def check_batchable(config: TrainConfig) -> None:
    """``ValueError`` (one line, naming the key) unless ``config``'s runs can be batched."""
    refusals = (
        (not isinstance(config.agent, HRLAgentConfig), "agent", config.agent.kind, "hrl"),
        (not isinstance(config.env, KDTEnvConfig), "env", config.env.name, "kdt"),
        (config.collector.kind != "single", "collector.kind", config.collector.kind, "single"),
    )
    for refused, key, value, wanted in refusals:
        if refused:
            raise ValueError(f"seed_group=batched: {key} must be {wanted!r}, got {value!r}")
    env = config.env
    if env.map is not None or env.layout != "per_run" or env.task is not None:
        raise ValueError(
            "seed_group=batched: env.map, env.task and env.layout=per_episode are not batched "
            "(each run's world is its seed's drawn layout)"
        )
    if env.compression not in ("tiles", "connected") or needs_warm_up(config):
        raise ValueError(
            f"seed_group=batched: env.compression must be 'tiles' or 'connected', got "
            f"{env.compression!r} (a fitted compression is fitted per run)"
        )
    worker = config.worker
    if worker.architecture == "multihead" and worker.trunk_sharing == "global":
        raise ValueError(
            "seed_group=batched: worker.trunk_sharing=global would share one trunk between the "
            "runs; use 'region'"
        )
    if worker.option_storage == "full":
        raise ValueError("seed_group=batched: worker.option_storage must be 'auto' or 'on_demand'")


class RunEpisodeLogs:
    """One :class:`~torchrl_hrl.experiment.episodes.EpisodeLog` per run, as the trainer's
    ``episodes`` component: ``count`` is the fewest any run has logged (what the checkpoint
    schedule follows), ``full`` when every run is; each run's finish (env steps, wall time) is
    kept with the logs."""

    def __init__(self, runs: int, limit: int | None) -> None:
        self.logs = [EpisodeLog(limit=limit) for _ in range(runs)]
        self.finished: list[dict | None] = [None] * runs

    @property
    def count(self) -> int:
        return min(log.count for log in self.logs)

    @property
    def full(self) -> bool:
        return all(log.full for log in self.logs)

    @property
    def runs_full(self) -> torch.Tensor:
        """Bool ``[runs]``: the runs that have their episodes."""
        return torch.tensor([log.full for log in self.logs])

    @property
    def ended(self) -> torch.Tensor:
        return torch.tensor([log.ended for log in self.logs])

    def record(
        self, batch, wall_s: float, *, env_steps: int, rows_per_run: int
    ) -> list[list[dict]]:
        """Each run's episodes of ``batch`` (``[runs * G, T]``), ``env_steps`` having been
        collected per run before it; returns each run's new rows."""
        # every run's episodes read at once, then dealt out: each run's in the order they ended
        columns, row = ended_episodes(batch, env_steps=env_steps, rows_per_step=rows_per_run)
        runs = len(self.logs)
        run_of = (row // rows_per_run).tolist()
        columns = {name: values.tolist() for name, values in columns.items()}
        per_run = [{name: [] for name in columns} for _ in range(runs)]
        for name, values in columns.items():
            for run, value in zip(run_of, values, strict=True):
                per_run[run][name].append(value)
        new_rows = []
        for run, log in enumerate(self.logs):
            new_rows.append(log.record_columns(per_run[run], wall_s))
            if log.full and self.finished[run] is None:
                self.finished[run] = {
                    "env_steps": env_steps + batch.numel() // runs,
                    "wall_s": wall_s,
                }
        return new_rows

    def state_dict(self) -> dict:
        return {"logs": [log.state_dict() for log in self.logs], "finished": list(self.finished)}

    def load_state_dict(self, state: dict) -> None:
        for log, log_state in zip(self.logs, state["logs"], strict=True):
            log.load_state_dict(log_state)
        self.finished = list(state["finished"])


class RunEpisodeCSVs:
    """Each run's ``episodes.csv``: an :class:`~torchrl_hrl.experiment.hooks.EpisodeCSV` per
    run over that run's log, fed that run's rows of each batch; no state of its own."""

    def __init__(self, paths: list[Path], logs: list[EpisodeLog]) -> None:
        self.files = [EpisodeCSV(path, log) for path, log in zip(paths, logs, strict=True)]

    def register(self, trainer: Trainer) -> None:
        for stage, op in (("setup", self.open), ("pre_steps_log", self.write)):
            trainer.register_op(stage, op)
        trainer.register_op("shutdown", self.close)

    def open(self) -> None:
        for file in self.files:
            file.open()

    def write(self, rows_per_run: list[list[dict]]) -> None:
        for file, rows in zip(self.files, rows_per_run, strict=True):
            file.write(rows)

    def close(self) -> None:
        for file in self.files:
            file.close()


class BatchedGroupTrainer(Trainer):
    """:class:`~torchrl_hrl.experiment.Trainer`'s loop over a batched group: the same
    collection, hooks, signals and checkpoints (the group's, in ``group_dir``), with the
    episodes logged per run (:class:`RunEpisodeLogs`, each run's ``episodes.csv``), the
    updater a :class:`~torchrl_hrl.runs.updater.RunUpdater` that stops a run's learning once it
    has its episodes, and a ``summary.json`` per run; :meth:`train` returns the runs'
    summaries. It shows no progress bar and writes no scalar logs (``logs/``): the learner's
    figures are every run's at once."""

    def __init__(
        self,
        collector,
        updater: RunUpdater,
        *,
        run_dirs: list[Path],
        run_configs: list[TrainConfig],
        group_dir: Path,
        steps_per_batch: int,
        episodes: int | None,
        env_steps: int | None,
        checkpoint_every: int,
        most_task_reward: int | None,
    ) -> None:
        runs = len(run_dirs)
        super().__init__(
            collector,
            updater,
            steps_per_batch=steps_per_batch,
            episodes=episodes,
            env_steps=None if env_steps is None else env_steps * runs,
            run_dir=None,
            checkpoint_every=0,
            progress=False,
            acting_state=SingleCollectorState.of(collector),
            most_task_reward=most_task_reward,
        )
        self.run_dirs, self.run_configs = run_dirs, run_configs
        self.episodes = RunEpisodeLogs(runs, episodes)
        self._modules["episodes"] = self.episodes
        # after the base class's hooks: the group's directory holds no run of its own
        self.run_dir, self.checkpoint_path = group_dir, group_dir / CHECKPOINT_NAME
        self._add(
            RunEpisodeCSVs([run_dir / EPISODES_CSV for run_dir in run_dirs], self.episodes.logs)
        )
        if checkpoint_every > 0:
            self._add(Checkpointer(every=checkpoint_every))
        self._filed: set[int] = set()  # the runs whose agent is in their directory

    @property
    def rows_per_run(self) -> int:
        return self.updater.layout.grids_per_run

    def _record(self, batch, wall_s: float) -> list[list[dict]]:
        env_steps = self.env_steps // self.updater.layout.runs  # every run steps as many
        return self.episodes.record(
            batch, wall_s, env_steps=env_steps, rows_per_run=self.rows_per_run
        )

    def _learn(self, batch) -> dict[str, float]:
        # a run learns from every batch up to the one its last episode ends in, as its run
        # alone does, and from none after: then it is filed and stays as it is
        figures = self.updater.learn(batch, episodes=self.episodes.ended)
        for run, finish in enumerate(self.episodes.finished):
            if finish is not None and run not in self._filed:
                self.file_run_agent(run)
        self.updater.learning = ~self.episodes.runs_full
        return figures

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        # their agents were filed in the batch they finished, before this checkpoint
        self._filed = {
            run for run, finish in enumerate(self.episodes.finished) if finish is not None
        }
        self.updater.learning = ~self.episodes.runs_full

    def run_agent(self, run: int) -> Agent:
        """Run ``run``'s part of the group's agent (options, manager, workers) as an agent of
        that run alone (:func:`~torchrl_hrl.runs.run_agent.copy_run_agent`), built from the
        run's seed without moving the group's random stream."""
        config = self.run_configs[run]
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(config.seed)
            alone = make_agent(config)
        copy_run_agent(self.updater.agent, self.updater.layout, run, alone)
        return alone

    def file_run_agent(self, run: int) -> Path:
        """``seed<k>/checkpoint.pt``: :meth:`run_agent`, which ``recipes/evaluate.py`` reads;
        written once, in the batch the run finishes (it stays as it is after that), or at the
        end of a group that ends before it does. It holds no trainer state: the group resumes
        as a group, from its own checkpoint."""
        config, alone = self.run_configs[run], self.run_agent(run)
        state = {
            "config": asdict(config),
            "learner": {
                "registry": alone.registry.state_dict(),
                "manager": alone.manager.state_dict(),
                "workers": alone.workers.state_dict(),
            },
            RUN_OF_A_GROUP: {"run": run, "seeds": len(self.run_configs)},
        }
        self._filed.add(run)
        remove_stale_temp_files(self.run_dirs[run], CHECKPOINT_NAME)  # a killed save's
        return save_checkpoint(state, self.run_dirs[run] / CHECKPOINT_NAME)

    def write_summary(self) -> list[dict]:
        """Each run's summary, written as its ``summary.json``; returned in seed order."""
        summaries = []
        runs = self.updater.layout.runs
        for run in set(range(runs)) - self._filed:  # an env-step budget ends them all at once
            self.file_run_agent(run)
        for run, (log, run_dir, run_config) in enumerate(
            zip(self.episodes.logs, self.run_dirs, self.run_configs)
        ):
            finish = self.episodes.finished[run] or {
                "env_steps": self.env_steps // runs,
                "wall_s": self.wall_before,
            }
            summary = {
                **summarise(
                    log,
                    env_steps=finish["env_steps"],
                    wall_s=finish["wall_s"],
                    most_task_reward=self.most_task_reward,
                ),
                **self.updater.run_summary_figures(run),
                "config": asdict(run_config),
                "changes": [],
                "seed_group": {"batched": True, "runs": runs, "group_wall_s": self.wall_before},
            }
            (run_dir / SUMMARY_JSON).write_text(json.dumps(summary, indent=2) + "\n")
            summaries.append(summary)
        return summaries


def make_batched_trainer(
    config: TrainConfig, seeds: list[int], group_dir: Path, *, resume: bool
) -> BatchedGroupTrainer:
    """Every part of the batched group of ``seeds`` built once from ``config``, seeded once;
    with ``resume`` the group's checkpoint is loaded, when it has one."""
    check_batchable(config)
    runs, grids = len(seeds), config.env.num_envs
    run_configs = [replace(config, seed=seed, resume=None, overwrite=False) for seed in seeds]
    base = make_compression(config)
    layout = RunLayout(runs=runs, grids_per_run=grids, regions_per_run=base.num_regions)
    stages = task_shape(config).num_stages
    group_config = replace(
        config,
        env=replace(config.env, num_envs=layout.num_grids),
        manager=replace(
            config.manager,
            capacity=runs * config.manager.option_capacity(base.num_regions, stages),
        ),
    )
    torch.manual_seed(seeds[0])  # the group's one stream (the envs draw from their own)
    # every run's grids in one env: its world and first starts are those of the run alone
    grids_side_by_side = KeyDoorTreasureEnv.side_by_side(
        [make_base_env(run, num_envs=grids) for run in run_configs]
    )
    if hasattr(base, "passable"):  # a layout-aware compression reads each run's walls
        base.passable = grids_side_by_side.passable_cells
    compression = RunCompression(base, layout)
    env = make_env(group_config, compression=compression, base_env=grids_side_by_side)
    agent = make_agent(group_config, compression, env.observation_spec, runs=runs)
    losses = make_losses(group_config, agent)
    for loss in vars(losses).values():
        loss.reduction = "none"
    readers = option_row_runs(agent, layout)
    optimizer = RunAdam(
        agent.workers.parameters(),
        lambda parameter: readers[parameter](parameter),
        runs=runs,
        lr=config.loss.lr,
        eps=config.loss.adam_eps,
    )
    replay = config.replay
    buffer = RunReplayBuffer(
        runs=runs,
        capacity=replay.capacity,
        batch_size=replay.batch_size,
        alpha=replay.alpha,
        beta=replay.beta,
        device=config.device,
    )
    updater = RunUpdater(
        agent,
        losses,
        optimizer,
        buffer,
        make_relabeler(group_config, agent),
        layout,
        sil_updates=config.loss.sil_updates,
        critic_updates=config.loss.critic_updates,
        max_grad_norm=config.loss.max_grad_norm,
    )
    collector = make_collector(group_config, agent.policy, env=env)
    trainer = BatchedGroupTrainer(
        collector,
        updater,
        run_dirs=[group_dir / seed_dir(seed) for seed in seeds],
        run_configs=run_configs,
        group_dir=group_dir,
        steps_per_batch=config.collector.steps_per_batch,
        episodes=config.episodes,
        env_steps=config.budget.env_steps,
        checkpoint_every=config.checkpoint_every,
        most_task_reward=most_task_reward(config),
    )
    checkpoint = group_dir / CHECKPOINT_NAME
    if resume and checkpoint.is_file():
        trainer.load_state_dict(load_checkpoint(checkpoint))
    return trainer


def run_batched(config: TrainConfig, seeds: list[int], group_dir: Path, *, resume: bool) -> dict:
    """Trains the batched group; returns each seed's summary. ``group_dir`` is opened by
    :func:`~torchrl_hrl.experiment.seed_group.run_group` (a fresh group's holds no checkpoint:
    an older group's is removed with it)."""
    trainer = make_batched_trainer(config, seeds, group_dir, resume=resume)
    return dict(zip(seeds, trainer.train()))


__all__ = [
    "BatchedGroupTrainer",
    "RunEpisodeCSVs",
    "RunEpisodeLogs",
    "check_batchable",
    "make_batched_trainer",
    "run_batched",
]
