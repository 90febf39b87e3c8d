# Defaults of recipes/train.py. Every field is documented in torchrl_hrl/trainers/config.py.
defaults:
  - train_schema
  - env: kdt8
  - worker: separate
  - manager: default
  - loss: default
  - replay: default
  - collector: default
  - logger: csv
  - _self_

seed: 0
episodes: 1000

hydra:
  job:
    chdir: false
  run:
    dir: runs/${hydra:runtime.choices.env}-${hydra:runtime.choices.worker}-seed${seed}
  sweep:
    dir: multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra:runtime.choices.env}-${hydra:runtime.choices.worker}-seed${seed}
