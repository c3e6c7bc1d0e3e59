# Two commands on a fresh machine: `make run` and `make test` (see README).
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
export MUJOCO_GL ?= egl

.PHONY: run test test-slow bench lint setup clean

setup: $(STAMP)

# torch==2.13.0 first: the CPU build that lies on these machines; a bare `torch`
# requirement would otherwise pull a multi-GB CUDA build.
# Then libmim-solvers is rebuilt for this CPU (cwbp_planner.native: CSQP's QP ~2x faster
# than the baseline-x86-64 wheel; ~2 min); NATIVE_SOLVERS=0 keeps the wheel, and a build
# that fails or does not pass its check leaves the wheel in place.
NATIVE_SOLVERS ?= 1
$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e '.[all]'
	@if [ "$(NATIVE_SOLVERS)" = 1 ]; then \
	  $(VENV)/bin/cwbp-planner native-solvers --build \
	    || echo "warning: the native libmim-solvers build failed; the PyPI wheel stays"; \
	fi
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

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

clean:
	rm -rf $(VENV) out .pytest_cache .ruff_cache *.egg-info
