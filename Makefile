# fvsa-env: the README's two commands and a few helpers. Every target creates and uses the
# virtualenv .venv/ in the repo root, and builds the Rust extension into it (editable).
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.deps-stamp

.PHONY: demo test build lint paper sweep train bench clean

# Create the virtualenv and install the Python dependencies (all extras).
$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q "maturin>=1.7,<2"
	$(PY) -m pip install -q numpy "gymnasium>=1.1" "pettingzoo>=1.25" "stable-baselines3>=2.4" \
		tqdm rich matplotlib scipy pytest ruff mypy
	touch $(STAMP)

# Build the Rust engine (release) and install fvsa_env editable into .venv.
build: $(STAMP)
	$(VENV)/bin/maturin develop --release -q

# The main job: analytic vs the shipped learned controller (and the no-avoid ablation) on
# randomized obstacle fields, built-in defaults; prints the table, writes out/eval/.
demo: build
	$(PY) -m fvsa_env evaluate --out out/eval

# Every test: Rust unit tests (no Python needed), then the Python suite.
test: build
	cargo test -q
	$(PY) -m pytest -q

# Linters: cargo fmt, clippy (deny warnings), ruff.
lint: build
	cargo fmt --check
	cargo clippy --all-targets -q -- -D warnings
	cargo clippy --features python -q -- -D warnings
	$(VENV)/bin/ruff check fvsa_env examples tests benchmarks
	$(VENV)/bin/ruff format --check fvsa_env examples benchmarks

# The paper's figures (out/paper/).
paper: build
	$(PY) examples/reproduce_paper.py --out out/paper

# Throughput benchmark (prints a table, writes out/bench/throughput.json).
bench: build
	$(PY) benchmarks/throughput.py --out out/bench/throughput.json

clean:
	rm -rf target $(VENV) out
