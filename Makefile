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

# Cargo (also under maturin) schedules its own jobs: `make test`'s `make -j2` does not hand
# its jobserver to these recipes, and an empty MAKEFLAGS keeps cargo from looking for it
# (it warned "the build environment is likely misconfigured").
CARGO := MAKEFLAGS= cargo
PIP   := MAKEFLAGS= $(PY) -m pip

.PHONY: demo test test-rust test-python-ready test-slow lint lint-rust lint-python build bench bench-quick clean

# (Set-up goes to stderr: `make bench`'s stdout is its JSON object alone, also on a fresh clone.)
$(STAMP): pyproject.toml
	@echo "set-up: $(VENV) and the Python dependencies" >&2
	@$(PYTHON) -m venv $(VENV) >&2
	@$(PIP) install --quiet --upgrade pip "maturin>=1.16,<2" >&2
	@$(PIP) install --quiet --no-build-isolation -e '.[test]' >&2
	@touch $(STAMP)

# Rebuild the native module (release) whenever Rust sources change. The package's
# bytecode is compiled too (an editable install has none, and with PYTHONDONTWRITEBYTECODE
# set every command would compile ~14 000 lines again: ~60 ms of each `amtc` run).
build: $(STAMP)
	$(PIP) install --quiet --no-build-isolation --no-deps -e .
	@$(PY) -m compileall -q python/amtc

demo: build
	$(VENV)/bin/amtc demo --out $(OUT)

# The Rust suite names the module's package and the benchmarks' beside amtc-core: the
# dependencies' features then resolve as in the module's build, so each build reuses what
# the other compiled (named alone, amtc-core resolved syn, serde, nalgebra … differently and
# compiled them all twice), and the benchmarks keep compiling (they hold no tests).
CARGO_TEST := $(CARGO) test --release -p amtc-core -p amtc-py -p amtc-bench

# The Rust side (format, tests, clippy) needs no venv, so it runs beside the Python set-up
# and lint (two jobs; each job's output is printed whole when it ends), then pytest.
test:
	@$(MAKE) --no-print-directory -j2 --output-sync=target test-rust test-python-ready
	$(PY) -m pytest --durations=12

test-rust: lint-rust
	$(CARGO_TEST)

test-python-ready: build lint-python

# The long parts (fault matrix at every speed-up, soaks, long fuzz runs): not in `make test`.
test-slow: build
	$(PY) -m pytest -m slow

# The bench extra (JSBSim, the plant baseline) once, into the same venv.
BENCH_STAMP := $(VENV)/.amtc-bench-deps
$(BENCH_STAMP): $(STAMP) pyproject.toml
	@echo "set-up: the bench extra (JSBSim)" >&2
	@$(PIP) install --quiet --no-build-isolation -e '.[test,bench]' >&2
	@touch $(BENCH_STAMP)

# The benchmarks' binaries, with the same packages named as in CARGO_TEST so the
# dependencies' features resolve the same way: after `make test` only the binaries link
# (named alone, amtc-bench compiled syn, serde, nalgebra … once more).
BENCH_BUILD := $(CARGO) build --release -q -p amtc-core -p amtc-py -p amtc-bench --bins

# stdout is the JSON object alone (the build's output goes to stderr).
bench: $(BENCH_STAMP)
	@$(MAKE) --no-print-directory -s build >&2
	@$(BENCH_BUILD) >&2
	@$(PY) bench/run.py

# Everything but the hour-long mission and the distributed flight.
bench-quick: $(BENCH_STAMP)
	@$(MAKE) --no-print-directory -s build >&2
	@$(BENCH_BUILD) >&2
	@$(PY) bench/run.py --quick

clean:
	rm -rf $(VENV) target $(OUT)

# The code habits `make test` keeps: rustfmt, clippy with warnings as errors, ruff and mypy.
lint: lint-rust lint-python

lint-rust:
	$(CARGO) fmt --all -- --check
	$(CARGO) clippy --release -q -p amtc-core -p amtc-py -p amtc-bench --all-targets -- -D warnings

lint-python: $(STAMP)
	$(VENV)/bin/ruff check python/amtc tests bench
	$(VENV)/bin/mypy
