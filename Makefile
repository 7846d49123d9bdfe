# amtc: the two commands of the README do all the set-up on a fresh machine
# (Python >= 3.11 and a Rust toolchain): a virtual environment in .venv, the Python
# dependencies, and the native core built in release mode.

PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.amtc-deps
OUT    ?= out

# maturin (installed into the venv) must be on PATH for the build backend.
export PATH := $(CURDIR)/$(VENV)/bin:$(PATH)

.PHONY: demo test build bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip "maturin>=1.16,<2"
	$(PY) -m pip install --quiet --no-build-isolation -e '.[test]'
	touch $(STAMP)

# Rebuild the native module (release) whenever Rust sources change.
build: $(STAMP)
	$(PY) -m pip install --quiet --no-build-isolation --no-deps -e .

demo: build
	$(VENV)/bin/amtc demo --out $(OUT)

test: build
	cargo test --release -p amtc-core
	cargo build --release -q -p amtc-bench   # the benchmarks keep compiling
	$(PY) -m pytest

bench: build
	$(PY) bench/run.py

clean:
	rm -rf $(VENV) target $(OUT)
