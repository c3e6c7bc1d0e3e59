# Two commands on a fresh machine: `make run` and `make test` (see README).
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
export MUJOCO_GL ?= egl

.PHONY: run test test-slow bench lint setup clean native-solvers

setup: $(STAMP)

# torch==2.13.0 first: the CPU build that lies on these machines; a bare `torch`
# requirement would otherwise pull a multi-GB CUDA build.
$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e '.[all]'
	touch $(STAMP)

run: $(STAMP)
	$(PY) -m cwbp_gym.demo --out out/g1_standing.png
	$(PY) -m cwbp_main --out out/main

test: $(STAMP)
	$(PY) -m pytest -q

test-slow: $(STAMP)
	$(PY) -m pytest -q -m slow

bench: $(STAMP)
	$(PY) -m pytest -q -m slow
	@for b in benchmarks/bench_*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

# libmim-solvers rebuilt for this CPU (cwbp_planner.native): an SQP iteration in 0.5-0.67x
# the wheel's time, ~2 min to build. Not part of the install: the wheel's plans are the
# same on every x86-64 machine (the shipped dataset's, `make run`'s), a native build's are
# this CPU's own. A build that fails or fails its check leaves the wheel in place.
native-solvers: $(STAMP)
	$(VENV)/bin/cwbp-planner native-solvers --build

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

clean:
	rm -rf $(VENV) out .pytest_cache .ruff_cache *.egg-info
