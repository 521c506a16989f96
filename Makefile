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

demo: $(STAMP)
	$(BIN)/suction episode synth --out demo/episodes/synthetic-0000.mcap --attempts 30 --seed 0 --overwrite
	$(BIN)/suction episode info demo/episodes/synthetic-0000.mcap

test: $(STAMP)
	$(BIN)/pytest -q

test-all: $(STAMP)
	$(BIN)/pytest -q -m ''

lint: $(STAMP)
	$(BIN)/ruff check .

bench: $(STAMP)
	$(BIN)/python benchmarks/episode_io.py

clean:
	rm -rf demo .pytest_cache .ruff_cache .mypy_cache
