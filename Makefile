# Two commands do all the set-up on a fresh machine:
#   make demo   creates .venv if needed and runs the main job on the embedded default
#   make test   creates .venv if needed and runs the test suite
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test test-all lint bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

# Reinstall when the project's dependencies change.
$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(STAMP)

# The main job: a complete small self-supervised run in the simulator, with its report
# (rerunning continues it, or, once finished, prints its results again).
demo: $(STAMP)
	$(BIN)/suction learn --preset demo --out demo/learn

test: $(STAMP)
	$(BIN)/pytest -q

test-all: $(STAMP)
	$(BIN)/pytest -q -m ''

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy suction_data suction_train sim_collect suction_loop cli benchmarks

bench: $(STAMP)
	$(BIN)/python benchmarks/episode_io.py
	$(BIN)/python benchmarks/collect.py
	$(BIN)/python benchmarks/build_dataset.py
	$(BIN)/python benchmarks/train.py
	$(BIN)/python benchmarks/detect.py

clean:
	rm -rf demo .pytest_cache .ruff_cache .mypy_cache
