# Defaults of recipes/transfer.py: the train recipe's groups and values (recipes/config/train.yaml),
# the number of tasks and the switches (TransferRunConfig and TransferConfig in
# torchrl_hrl/experiment/config.py, where every field is documented; transfer.env_ids names the
# tasks of env=gym).
defaults:
  - transfer_schema
  - env: kdt8
  - agent: hrl  # a transfer run needs the hierarchy
  - worker: separate
  - manager: default
  - loss: default
  - replay: default
  - collector: default
  - logger: csv
  # -m runs the jobs in parallel, one per core (joblib's n_jobs=-1, one torch thread each);
  # hydra/launcher=fork does too, each job forked from the sweep's process (no import per job),
  # =basic runs them one after the other, =slurm on a Slurm cluster, =ray_cluster on a Ray
  # cluster (torchrl_hrl/experiment/cli/config/hydra/launcher/)
  - override hydra/launcher: joblib
  - override hydra/job_logging: stdout  # no train.log: the directory holds only the runs
  - _self_

seed: 0
episodes: 1000
tasks: 3  # task i of the run is env.task + i * task_stride (null: 0 + ...); env.keep_door=true needs env.task=0
task_stride: 1  # 0: the first task again and again (the most transfer can save)

hydra:
  callbacks:
    sweep_clock:  # <sweep dir>/sweep.json: the launcher and the sweep's wall time
      _target_: torchrl_hrl.experiment.cli.sweep_jobs.SweepClock
    sweep_stop:  # Ctrl-C / SIGTERM: the running jobs checkpoint, the others do not start
      _target_: torchrl_hrl.experiment.cli.sweep_stop.SweepStop
  output_subdir: null
  job:
    chdir: false
  run:
    # as the train recipe's, with a transfer- prefix; the digest covers tasks and switches too
    dir: runs/transfer-${run_env:${hydra:runtime.choices.env}}-${run_agent:${hydra:runtime.choices.agent},${hydra:runtime.choices.worker}}-seed${seed}-${run_digest:}
  sweep:
    dir: multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: transfer-${run_env:${hydra:runtime.choices.env}}-${run_agent:${hydra:runtime.choices.agent},${hydra:runtime.choices.worker}}-seed${seed}-${run_digest:}
