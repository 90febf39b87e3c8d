# Each job of a sweep as a Ray task on a running Ray cluster (started with `ray start --head`
# on the head node and `ray start --address=<head>:6379` on the others). hydra-ray-launcher is
# the optional extra `pip install -e ".[ray]"`, which `make setup` leaves out: it pins
# cloudpickle<3, which the joblib launcher's joblib does not accept. Then:
#   python recipes/train.py -m hydra/launcher=ray_cluster env=kdt8,kdt16 \
#       worker=separate,multihead seed=0,1,2,3,4,5,6,7,8,9
# Not run by the tests (the extra is not installed there).
defaults:
  - ray

ray:
  init:
    address: auto  # join the running cluster (null: start a local one in this process)
  remote:
    num_cpus: 1  # one core per job: the recipe runs one torch thread
