# Two entry points (README): `make demo` and `make test`. Both create .venv on first use.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
OUT ?= out/demo

.PHONY: demo test test-fast test-ros2 lint bench setup setup-dev setup-ros2 clean

# What the demo needs: mrta and its dependencies, nothing else.
$(BIN)/mrta: pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e .
	$(BIN)/rerun analytics disable >/dev/null 2>&1 || true
	# the compiled kernels (numba), compiled once here: every run, test and node then loads them (mrta/run/kernels.py)
	OPENBLAS_NUM_THREADS=1 $(BIN)/python -m mrta.run.kernels
	touch $(BIN)/mrta

setup: $(BIN)/mrta

# The test and lint tools (the test and dev extras).
$(VENV)/.dev: $(BIN)/mrta
	$(BIN)/python -m pip install -q -e '.[test,dev]'
	touch $@

setup-dev: $(VENV)/.dev

# ROS 2 robots (agents/ros2.py): ~260 MB of wheels, for `mrta agent --body ros2` and the ROS 2 tests, which
# `make test` (CI) runs; without them those tests skip, saying why.
$(VENV)/.ros2: $(BIN)/mrta
	$(BIN)/python -m pip install -q -e '.[ros2]' || echo "the ros2 extra did not install: ROS 2 tests will be skipped"
	touch $@

setup-ros2: $(VENV)/.ros2

# The main job: both paper experiments, robust and baseline, with plots and Rerun recordings.
demo: setup
	OPENBLAS_NUM_THREADS=1 $(BIN)/mrta run exp1 --mode both --out $(OUT)/exp1
	OPENBLAS_NUM_THREADS=1 $(BIN)/mrta run exp2 --mode both --out $(OUT)/exp2
	@echo "plots and recordings in $(OUT)/exp1 and $(OUT)/exp2"

# Two pytest-xdist workers, each running one test file (or group of files, tests/conftest.py) at a time, the
# longest groups first: a real-time test waits on the clock while the other worker computes.
XDIST := -n 2 --dist loadgroup --no-loadscope-reorder

# Every test, the slow system tests included (what CI runs); the 25 slowest listed at the end (its time:
# docs/performance.md sec. 1).
test: setup-dev setup-ros2 lint
	OPENBLAS_NUM_THREADS=1 $(BIN)/python -m pytest -q $(XDIST) --durations=25

# Lint, format and type check (ruff, mypy through .ci/mypy); pre-commit runs the same hooks (.pre-commit-config.yaml).
lint: setup-dev
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/python .ci/mypy

# The fast part alone, for development.
test-fast: setup-dev
	OPENBLAS_NUM_THREADS=1 $(BIN)/python -m pytest -q $(XDIST) -m "not system"

# The ROS 2 tests alone (a TurtleBot-like rclpy robot as a team member); part of `make test` too.
test-ros2: setup-dev setup-ros2
	OPENBLAS_NUM_THREADS=1 $(BIN)/python -m pytest -q tests/ros2

bench: setup
	OPENBLAS_NUM_THREADS=1 $(BIN)/mrta bench solver

clean:
	rm -rf $(VENV) out .pytest_cache
