# fvsa-env: the README's two commands and a few helpers. Every target creates and uses the
# virtualenv .venv/ in the repo root, and builds the Rust extension into it (editable).
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.deps-stamp

# A second, small virtualenv with the newest gymnasium the package supports: Ray's RLlib
# (the [ray] extra, in .venv) pins an older one, so the env/API tests run on both.
GYM_VENV  := .venv-gym
GYM_PY    := $(GYM_VENV)/bin/python
GYM_STAMP := $(GYM_VENV)/.deps-stamp

.PHONY: demo test test-gym-latest build lint paper sweep train bench clean

# Extras of pyproject.toml that `make build` installs (their lists live there only).
EXTRAS ?= rl,plot,test,ray

# The requirements of extras $(1) (space-separated: make splits call arguments at commas),
# read from pyproject.toml, shell-quoted.
extra_reqs = $(shell $(PYTHON) -c "import tomllib; d = tomllib.load(open('pyproject.toml', 'rb'))['project']; print(' '.join(\"'\" + r + \"'\" for x in '$(1)'.split() for r in d['optional-dependencies'][x]))")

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

# The env/API tests on the newest gymnasium and PettingZoo (no Ray, no SB3 there), against
# the extension that `build` put into fvsa_env/.
$(GYM_STAMP): pyproject.toml Makefile
	$(PYTHON) -m venv $(GYM_VENV)
	$(GYM_PY) -m pip install -q --upgrade pip
	$(GYM_PY) -m pip install -q --upgrade numpy $(call extra_reqs,gym plot) pytest
	touch $(GYM_STAMP)

test-gym-latest: build $(GYM_STAMP)
	$(GYM_PY) -c "import gymnasium, pettingzoo; print('gymnasium', gymnasium.__version__, 'pettingzoo', pettingzoo.__version__)"
	PYTHONPATH=$(CURDIR) $(GYM_PY) -m pytest -q tests/test_envs.py tests/test_pettingzoo.py -k "not sb3"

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
