# fvsa-env: the README's two commands and a few helpers. Every target creates and uses the
# virtualenv .venv/ in the repo root, and builds the Rust extension into it (editable).
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.deps-stamp

# A second, small virtualenv with the newest gymnasium the package supports: Ray's RLlib
# (the [ray] extra, in .venv) pins an older one, so the env/API tests run on both. The
# package is installed there editable too, with its [test-gym] extra.
GYM_VENV  := .venv-gym
GYM_PY    := $(GYM_VENV)/bin/python
GYM_STAMP := $(GYM_VENV)/.deps-stamp

.PHONY: demo test test-gym-latest build lint paper sweep train bench clean

# Extras of pyproject.toml that `make build` installs (their lists live there only).
EXTRAS ?= rl,plot,test,ray

# Create the virtualenv with maturin; the package's dependencies come from its extras.
$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q "maturin>=1.7,<2"
	touch $(STAMP)

# Build the Rust engine (release) and install fvsa_env editable into .venv, with the
# dependencies of the extras $(EXTRAS).
build: $(STAMP)
	$(VENV)/bin/maturin develop --release -q --extras $(EXTRAS)

# The main job: analytic vs the shipped learned controller (and the no-avoid ablation) on
# randomized obstacle fields, built-in defaults; prints the table, writes out/eval/.
demo: build
	$(PY) -m fvsa_env evaluate --out out/eval

# Every test: Rust unit tests (no Python needed), then the Python suite.
test: build
	cargo test -q
	$(PY) -m pytest -q
	$(MAKE) test-gym-latest

# The env/API tests on the newest gymnasium and PettingZoo (no Ray, no SB3 there). The
# virtualenv is made afresh (so it has the newest versions), and maturin installs the
# package into it with the extension `build` compiled (cargo has nothing to rebuild).
$(GYM_STAMP): pyproject.toml Makefile | build
	rm -rf $(GYM_VENV)
	$(PYTHON) -m venv $(GYM_VENV)
	$(GYM_PY) -m pip install -q --upgrade pip
	VIRTUAL_ENV=$(CURDIR)/$(GYM_VENV) $(VENV)/bin/maturin develop --release -q --extras test-gym
	touch $(GYM_STAMP)

test-gym-latest: build $(GYM_STAMP)
	$(GYM_PY) -c "import gymnasium, pettingzoo; print('gymnasium', gymnasium.__version__, 'pettingzoo', pettingzoo.__version__)"
	$(GYM_PY) -m pytest -q tests/test_envs.py tests/test_pettingzoo.py -k "not sb3"

# Linters: cargo fmt, clippy (deny warnings), ruff (lint and format), mypy on the package
# (configured in pyproject.toml).
lint: build
	cargo fmt --check
	cargo clippy --all-targets -q -- -D warnings
	cargo clippy --features python -q -- -D warnings
	$(VENV)/bin/ruff check fvsa_env examples tests benchmarks
	$(VENV)/bin/ruff format --check fvsa_env examples tests benchmarks
	$(VENV)/bin/mypy

# The paper's figures (out/paper/).
paper: build
	$(PY) examples/reproduce_paper.py --out out/paper

# Throughput benchmark (prints a table, writes out/bench/throughput.json).
bench: build
	$(PY) benchmarks/throughput.py --out out/bench/throughput.json

clean:
	rm -rf target $(VENV) $(GYM_VENV) out
