# fracgear: `make demo` builds the FMUs and runs the default experiment; `make test` runs ruff and the
# suite without the slow tests, `make test-all` all of it.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: install test test-all demo fmus clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[test]"
	touch $(STAMP)

install: $(STAMP)

# `make test`: ruff, then the suite without the tests marked slow (at most 6 minutes on an idle 2-core
# machine); `make test-all`: that, then the slow ones (valgrind, emulators, cross builds, 1e6-step and
# long runs, the longer benchmark runs). One BLAS thread per process: the solvers' small matrix
# products gain nothing from threads, and two pytest workers with two BLAS threads each
# oversubscribe a 2-core machine.
PYTEST := OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 $(PY) -m pytest -n 2 -q --durations=15

test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(PYTEST) -m "not slow"

test-all: test
	$(PYTEST) -m slow

# FMUs (FMI 2.0 + FMI 3.0), rebuilt when the slaves, the library or the build script change;
# build_fmu.py validates them (fmpy validate, fmutool -check, smoke run) and fails loudly.
FMU_STAMP := dist/.fmus-built
FMU_DEPS  := build_fmu.py pyproject.toml tools/smoke_run.py $(shell find fmu_src -name "*.py" -o -name "*.c" -o -name "*.h")

$(FMU_STAMP): $(STAMP) $(FMU_DEPS)
	$(PY) build_fmu.py --dest dist
	touch $(FMU_STAMP)

fmus: $(FMU_STAMP)

# The default experiment through `fmpy simulate` with examples/demo_input.csv: summary + out/demo.png
demo: $(STAMP) $(FMU_STAMP)
	$(PY) examples/demo.py --fmu dist/GearTransmission.fmu --input examples/demo_input.csv --out out

clean:
	rm -rf dist build .pytest_cache

# Benchmarks (docs/performance.md): `make bench` runs them all (~15 min on 2 shared cores) and
# refreshes the tables and figures of docs/performance.md; `make bench-quick` is a short run (65 s measured on an idle machine, plus 14 s for bench_mesh)
# whose report goes to benchmarks/results/report_quick.md. The `bench` extra adds pycaputo.
BENCH_STAMP := $(VENV)/.installed-bench

$(BENCH_STAMP): $(STAMP) pyproject.toml
	$(PY) -m pip install --quiet -e ".[bench]"
	touch $(BENCH_STAMP)

.PHONY: bench bench-quick
bench: $(BENCH_STAMP) $(FMU_STAMP)
	$(PY) benchmarks/run_all.py

bench-quick: $(BENCH_STAMP) $(FMU_STAMP)
	$(PY) benchmarks/run_all.py --quick

# Emulators that tests/test_native_cross.py runs the cross-built native FMU binaries under (it skips
# those tests without them): qemu-user + the arm64 C library for aarch64 Linux, wine64 for win64.
.PHONY: native-emulators
native-emulators:
	apt-get install -y --no-install-recommends qemu-user libc6-arm64-cross wine64
