# aodjax: every target runs inside .venv, which `make setup` builds from nothing (a fresh machine has only Python).
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
export JAX_PLATFORMS ?= cpu
# Two XLA devices on the CPU: sweeps shard their runs over both cores.
export JAX_NUM_CPU_DEVICES ?= 2


.PHONY: setup setup-bench precompute train-all studies test bench report calibrate calibrate-edge-keep clean-results \
        clean-cache

setup: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install -q --upgrade pip
	$(VENV)/bin/pip install -q -e '.[dev]'
	touch $@

# Optional: PyTorch (torch 2.13.0; the references run on the CPU) for the reference columns of `make bench`; without it those columns are empty.
setup-bench: setup
	$(VENV)/bin/pip install -q -e '.[dev,bench]'

precompute: setup
	$(PY) -m experiments.cli precompute

train-all: setup
	$(PY) -m experiments.cli train-all

# The runs that only deepen one table (experiments/studies: Table 3 at 4x and 16x the learning steps); their
# committed results show in the report, labelled with the commit and date they ran on.
studies: setup
	$(PY) -m experiments.cli studies

# Test files spread over TEST_WORKERS processes (pytest-xdist), each file in one (its module fixtures built once).
TEST_WORKERS ?= 2
test: setup
	$(PY) -m pytest -n $(TEST_WORKERS) --dist loadfile

bench: setup
	$(PY) -m experiments.cli bench

# The history paper's floors per test scan of the default bundle beside the real AVD's, at each candidate detector
# temperature; the best is written into the bundle (results/calibration.json; docs/decisions.md D8.5).
calibrate: setup
	$(PY) -m experiments.cli calibrate --choose-temperature

# The layout's share of moves (HomeScale.edge_keep) searched with the temperature on the default bundle's homes
# (results/calibration_edge_keep.json; docs/decisions.md D8.6): HOME_SCALES holds the value it chooses.
calibrate-edge-keep: setup
	$(PY) -m experiments.cli calibrate --choose-edge-keep

report: setup
	$(PY) -m experiments.cli report

# Generated results only: the per-task cache of the experiments (results/cache); results/bench.json and the
# committed results files stay.
clean-results:
	rm -rf results/cache

# The persistent XLA compilation cache of the run commands (experiments/cli.py use_compilation_cache).
clean-cache:
	rm -rf .cache/xla
