# Bootstrap and everyday commands. `make setup` is idempotent: it does nothing when the venv is current.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: setup train sweep transfer demo test lint bench clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	# torch is pinned in the same pip command as the package: an unpinned resolve pulls a multi-GB CUDA build
	$(PY) -m pip install --quiet "torch==2.13.0" "torchrl==0.15.0" "tensordict==0.15.7" "minigrid==3.3.0" -e ".[dev,slurm]"
	touch $(STAMP)

setup: $(STAMP)

RUN := runs/kdt8-separate-seed0

# the main job: 1000 episodes of 8x8 with separate worker networks, then the plots; a second
# `make train` only plots (the run is there), and a killed one says how to resume it
train: setup $(RUN)/summary.json
	$(PY) recipes/plot.py $(RUN)

$(RUN)/summary.json: | setup
	$(PY) recipes/train.py hydra.run.dir=$(RUN)

# the thesis protocol (docs/RESULTS.md): 16x16 and 8x8 (the longer runs first), both worker
# architectures, seeds 0-9, 1000 episodes each, one job per config and core (LAUNCHER=basic: one
# after the other; fork: each job forked from the sweep's process; slurm: on a cluster), then
# the plots and results.md with the sweep's wall time (into PLOTS); a second `make sweep` only
# plots. SWEEP_ARGS adds overrides to every job.
# SEED_GROUP: how a job trains its config's seeds: batched (all through one learner,
# torchrl_hrl/experiment/batched_group.py), in_turn (one after the other, each as alone) or
# none (one job per seed)
LAUNCHER ?= joblib
SEEDS ?= 0,1,2,3,4,5,6,7,8,9
SEED_GROUP ?= batched
SWEEP ?= multirun/thesis-$(LAUNCHER)-$(SEED_GROUP)
PLOTS ?= $(SWEEP)
SWEEP_ARGS ?=
ifeq ($(SEED_GROUP),none)
SWEEP_SEEDS := seed=$(SEEDS)
else
SWEEP_SEEDS := seeds=[$(SEEDS)] seed_group=$(SEED_GROUP)
endif

sweep: setup $(SWEEP)/sweep.json
	$(PY) recipes/plot.py $(SWEEP) --out $(PLOTS)

$(SWEEP)/sweep.json: | setup
	$(PY) recipes/train.py -m hydra/launcher=$(LAUNCHER) env=kdt16,kdt8 \
		worker=separate,multihead $(SWEEP_SEEDS) hydra.sweep.dir=$(SWEEP) $(SWEEP_ARGS)

# the transfer experiment (docs/RESULTS.md, "Transfer between tasks"): 16x16 and 8x8, both
# architectures, worlds 0-4, 3 tasks of 300 episodes each, transfer and scratch, one job per
# core, then the table; a second `make transfer` only prints the table. TRANSFER_ARGS adds
# overrides to every job (e.g. transfer.keep_buffer=false for an ablation, with its own TRANSFER).
TRANSFER ?= multirun/transfer-$(LAUNCHER)
WORLDS ?= 0,1,2,3,4
TRANSFER_EPISODES ?= 300
TRANSFER_ARGS ?=

transfer: setup $(TRANSFER)/sweep.json
	$(PY) recipes/transfer_table.py $(TRANSFER)

$(TRANSFER)/sweep.json: | setup
	$(PY) recipes/transfer.py -m hydra/launcher=$(LAUNCHER) env=kdt16,kdt8 \
		worker=separate,multihead seed=$(WORLDS) tasks=3 episodes=$(TRANSFER_EPISODES) \
		logger.progress=false hydra.sweep.dir=$(TRANSFER) $(TRANSFER_ARGS)

demo: setup
	$(PY) recipes/demo.py

# one pytest worker per core (pytest-xdist), each test file on one worker so that its
# module-scoped fixtures (tiny training runs) are made once
test: setup
	$(PY) -m pytest -q -n auto --dist loadfile

lint: setup
	$(VENV)/bin/ruff check .

bench: setup
	$(PY) benchmarks/env_throughput.py

clean:
	rm -rf $(VENV) outputs multirun runs
