# The two set-up commands of the README: `make demo` and `make test`.
# Both create or reuse .venv/ at the repo root and install what they need.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test test-slow lint format type check bench acceptance clean clean-jit

$(PY):
	@$(PYTHON) -c 'import sys; assert sys.version_info >= (3, 11), "Python 3.11+ is required (got " + sys.version.split()[0] + "); set PYTHON=python3.11"'
	$(PYTHON) -m venv $(VENV)

# torch is pinned here, not in pyproject: 2.13.0 is the CPU build on this machine's disk;
# a looser range would pull several GB of CUDA wheels.
$(STAMP): $(PY) pyproject.toml
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q "torch==2.13.0"
	$(PY) -m pip install -q -e ".[dev,mujoco,mcap,ray,ros2]"
	@touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/sonar-env demo --out runs/demo

# The README's test command (and CI's): lint, format check, types, then the tests.
test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy
	$(PY) -m pytest

test-slow: $(STAMP)
	$(PY) -m pytest -m slow

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

format: $(STAMP)
	$(VENV)/bin/ruff format .
	$(VENV)/bin/ruff check --fix .

type: $(STAMP)
	$(VENV)/bin/mypy

check: lint type test

acceptance: $(STAMP)
	../shared/acceptance/run-all

# numba's cached machine code: a kernel is not recompiled when only a kernel it calls, in
# another module, changes (sonar_env/acoustics/special.py): run this after editing one.
clean-jit:
	find recon sonar_env agents \( -name '*.nbi' -o -name '*.nbc' \) -delete

clean: clean-jit
	rm -rf $(VENV) build *.egg-info
