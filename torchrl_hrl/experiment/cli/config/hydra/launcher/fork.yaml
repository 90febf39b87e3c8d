# Each job of a sweep in a process forked from the sweep's own, n_jobs at a time (-1: one per
# usable core): no import of torch per job, no clean-up at its end
# (hydra_plugins/torchrl_hrl_fork_launcher/fork_launcher.py). E.g. 10 seeds of 8x8 as two batched
# groups of five, one per core:
#   python recipes/train.py -m hydra/launcher=fork 'seeds=[0,1,2,3,4],[5,6,7,8,9]' seed_group=batched
_target_: hydra_plugins.torchrl_hrl_fork_launcher.fork_launcher.ForkLauncher
n_jobs: -1
