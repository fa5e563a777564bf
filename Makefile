# Python >= 3.12 (ArviZ 1.x, JAX 0.12); pyenv shims sometimes refuse python3.12 outside a pinned
# directory, so fall back to any pyenv-installed 3.12+ interpreter.
PY ?= $(shell for c in python3.12 python3.13 $(wildcard $(HOME)/.pyenv/versions/3.1[2-9]*/bin/python3); do \
	$$c -c 'import sys; assert sys.version_info >= (3, 12)' 2>/dev/null && echo $$c && break; done)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup demo test bench lint clean

$(STAMP): pyproject.toml
	@test -n "$(PY)" || { echo 'error: Python >= 3.12 not found; install python3.12' >&2; exit 1; }
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[dev]"
	touch $(STAMP)

setup: $(STAMP)

demo: setup
	$(BIN)/rowbayes demo --out demo_out

test: setup
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q -n 2 --dist loadfile --durations=25

bench: setup
	$(BIN)/python -m pip install --quiet -e ".[dev,bench]"
	$(BIN)/python benchmarks/run.py --out benchmarks/RESULTS.md

lint: setup
	$(BIN)/ruff check .

clean:
	rm -rf $(VENV) demo_out .pytest_cache
