# Each job of a sweep as one task of a Slurm job array, through submitit (hydra-submitit-launcher;
# `make setup` installs it). The same sweep as on one machine, e.g. on partition cpu:
#   python recipes/train.py -m hydra/launcher=slurm hydra.launcher.partition=cpu \
#       env=kdt8,kdt16 worker=separate,multihead seed=0,1,2,3,4,5,6,7,8,9
# Every key of SlurmQueueConf (hydra_plugins/hydra_submitit_launcher/config.py) can be set the
# same way; jobs' logs are under <sweep dir>/.submitit/<job id>/.
defaults:
  - submitit_slurm

cpus_per_task: 1  # the recipe runs one torch thread per job
tasks_per_node: 1  # one process per job
mem_gb: 4  # memory per job in GB (sbatch --mem)
timeout_min: 60  # minutes per job: a 1000-episode 16x16 run takes under one (README)
array_parallelism: 256  # at most this many jobs of the sweep run at once
