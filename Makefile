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

.PHONY: demo test test-fast test-gym-latest build lint paper bench tables clean

# Extras of pyproject.toml that `make build` installs (their lists live there only).
EXTRAS ?= rl,plot,test,ray

# Packages are installed by uv (maturin develop --uv), not pip: uv unpacks each wheel once
# into its cache and hard-links it into the virtualenv, so the install needs about the
# installed size on disk (6.5 GB, 5.2 GB of it torch with its CUDA libraries), where pip
# holds every downloaded wheel besides (3.3 GB more at its peak), and it takes a fraction of
# pip's time. The cache is kept in the repo (.uv-cache/, removed by `make clean`) so that it
# is on the virtualenvs' file system: across file systems uv copies, and the cache and the
# copy would need twice the installed size. uv reads the platform's certificate store as
# pip does, and is given the index and timeout that the environment gives pip (uv reads no
# PIP_* setting). Where uv cannot install, `build` says so and installs with pip.
export UV_CACHE_DIR ?= $(CURDIR)/.uv-cache
export UV_SYSTEM_CERTS ?= 1
ifneq ($(PIP_INDEX_URL),)
export UV_DEFAULT_INDEX ?= $(PIP_INDEX_URL)
endif
ifneq ($(PIP_EXTRA_INDEX_URL),)
export UV_INDEX ?= $(PIP_EXTRA_INDEX_URL)
endif
ifneq ($(PIP_DEFAULT_TIMEOUT),)
export UV_HTTP_TIMEOUT ?= $(PIP_DEFAULT_TIMEOUT)
endif
UV_PATH := PATH="$(CURDIR)/$(VENV)/bin:$$PATH"
# maturin develop with uv, or with pip where uv fails: $(call develop,EXTRAS)
develop = $(UV_PATH) $(VENV)/bin/maturin develop --release -q --uv --extras $(1) || \
	{ echo "uv could not install the extras $(1); installing them with pip" >&2; \
	  $(VENV)/bin/maturin develop --release -q --extras $(1); }

# Create the virtualenv with maturin and uv; the package's dependencies come from its extras.
$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q "maturin>=1.7,<2" "uv>=0.13"
	touch $(STAMP)

# Build the Rust engine (release) and install fvsa_env editable into .venv, with the
# dependencies of the extras $(EXTRAS).
build: $(STAMP)
	$(call develop,$(EXTRAS))

# The main job: analytic vs the shipped learned controller (and the no-avoid ablation) on
# randomized obstacle fields, built-in defaults; prints the table, writes out/eval/. The
# directory is this target's own: --overwrite, so that a second `make demo` replaces the
# first one's files (evaluate refuses a directory that is not empty otherwise).
demo: build
	$(PY) -m fvsa_env evaluate --out out/eval --overwrite

# Every test: Rust unit tests (no Python needed), then the Python suite on PYTEST_WORKERS
# processes (pytest-xdist; a test file's tests stay together, in order, on one of them:
# the README test's commands build on each other). PYTEST_WORKERS=0 runs it in this process.
PYTEST_WORKERS ?= 2
PYTEST = $(PY) -m pytest -q -n $(PYTEST_WORKERS) --dist loadfile
test: build
	cargo test -q
	$(PYTEST)
	$(MAKE) test-gym-latest

# The fast tier: every test not marked slow (a few minutes; `make test` runs them all).
test-fast: build
	cargo test -q
	$(PYTEST) -m "not slow"

# The env/API tests on the newest gymnasium and PettingZoo (no Ray, no SB3 there). The
# virtualenv is made afresh (so it has the newest versions), and maturin installs the
# package into it with the extension `build` compiled (cargo has nothing to rebuild).
$(GYM_STAMP): pyproject.toml Makefile | build
	rm -rf $(GYM_VENV)
	$(PYTHON) -m venv $(GYM_VENV)
	export VIRTUAL_ENV=$(CURDIR)/$(GYM_VENV); $(call develop,test-gym)
	touch $(GYM_STAMP)

test-gym-latest: build $(GYM_STAMP)
	$(GYM_PY) -c "import gymnasium, pettingzoo; print('gymnasium', gymnasium.__version__, 'pettingzoo', pettingzoo.__version__)"
	$(GYM_PY) -m pytest -q -n $(PYTEST_WORKERS) --dist loadfile tests/test_envs.py tests/test_pettingzoo.py -k "not sb3"

# Linters: cargo fmt, clippy and rustdoc (deny warnings), ruff (lint and format), mypy on the package
# (configured in pyproject.toml).
lint: build
	cargo fmt --check
	cargo clippy --all-targets -q -- -D warnings
	cargo clippy --features python -q -- -D warnings
	RUSTDOCFLAGS="-D warnings" cargo doc --no-deps -q
	$(VENV)/bin/ruff check fvsa_env examples tests benchmarks
	$(VENV)/bin/ruff format --check fvsa_env examples tests benchmarks
	$(VENV)/bin/mypy

# The paper's figures (out/paper/).
paper: build
	$(PY) examples/reproduce_paper.py --out out/paper

# Throughput benchmark (prints a table, writes out/bench/throughput.json).
bench: build
	$(PY) benchmarks/throughput.py --out out/bench/throughput.json

# Every published table, figure and JSON regenerated from its command, in dependency order:
# the gain sweeps, `make build` if the tuned gains changed (the engine embeds them), the
# evaluations, the paper's figures, the measurements (hours of CPU; docs/results.md lists
# them). ONLY=a,b runs those artifacts only, DRY_RUN=1 lists the commands and their cost,
# BEFORE=DIR gives the before/after comparisons an older build's fvsa_env package.
tables: build
	$(PY) examples/regenerate_tables.py $(if $(ONLY),--only $(ONLY)) $(if $(DRY_RUN),--dry-run) $(if $(BEFORE),--before $(BEFORE))

clean:
	rm -rf target $(VENV) $(GYM_VENV) .uv-cache out
