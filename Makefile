# Bootstrap and everyday commands. `make setup` is idempotent: it does nothing when the venv is current.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: setup train test lint bench clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	# torch is pinned in the same pip command as the package: an unpinned resolve pulls a multi-GB CUDA build
	$(PY) -m pip install --quiet "torch==2.13.0" "torchrl==0.14.1" "tensordict==0.14.3" -e ".[dev]"
	touch $(STAMP)

setup: $(STAMP)

train: setup
	$(PY) recipes/demo.py

test: setup
	$(PY) -m pytest -q

lint: setup
	$(VENV)/bin/ruff check .

bench: setup
	$(PY) benchmarks/env_throughput.py

clean:
	rm -rf $(VENV) outputs multirun
