# Defaults of recipes/train.py. Every field is documented where it is defined: the run's groups in
# torchrl_hrl/experiment/config.py, the env= families in torchrl_hrl/envs/<family>/config.py
# (registered in torchrl_hrl/envs/family.py), the agent= kinds in torchrl_hrl/experiment/agents/.
defaults:
  - train_schema
  - env: kdt8
  - agent: hrl  # or flat_ppo / flat_sil: the flat baselines on the same env and budget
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
  - override hydra/job_logging: stdout  # no train.log: a run directory holds only the run
  - _self_

seed: 0
seeds: null  # a seed group: seeds=[0,1,2] trains one run per seed in this process
episodes: 1000

hydra:
  callbacks:
    sweep_clock:  # <sweep dir>/sweep.json: the launcher and the sweep's wall time
      _target_: torchrl_hrl.experiment.cli.sweep_jobs.SweepClock
    sweep_stop:  # Ctrl-C / SIGTERM: the running jobs checkpoint, the others do not start
      _target_: torchrl_hrl.experiment.cli.sweep_stop.SweepStop
  output_subdir: null  # the recipe writes config.yaml itself, once the run is accepted
  job:
    chdir: false
  run:
    # run_env: the env group (and a MiniGrid or gymnasium env's id); run_seed: seed<seed>, or a
    # seed group's seeds<first>-<last>; run_digest: eight hex digits of the whole config
    # (torchrl_hrl/experiment/cli/config_store.py), so two runs that differ in any value never
    # share a directory
    dir: runs/${run_env:${hydra:runtime.choices.env}}-${run_agent:${hydra:runtime.choices.agent},${hydra:runtime.choices.worker}}-${run_seed:${seed},${seeds}}-${run_digest:}
  sweep:
    dir: multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${run_env:${hydra:runtime.choices.env}}-${run_agent:${hydra:runtime.choices.agent},${hydra:runtime.choices.worker}}-${run_seed:${seed},${seeds}}-${run_digest:}
