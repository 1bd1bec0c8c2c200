# fracgear: `make demo` sets up .venv, builds the FMUs for this machine and runs the default experiment;
# `make fmus-all` adds the native FMUs' binaries for Windows, macOS and Linux aarch64; `make test` runs
# ruff and the suite without the slow tests, `make test-all` all of it. No system C compiler is needed:
# the native FMUs are compiled with zig from the [fmu] extra (the ziglang package).
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
# one line per stage, so that no step runs for minutes without saying what it does
stage   = @printf '\n==> %s\n' "$(1)"

.PHONY: install test test-all demo fmus fmus-all clean

# One environment for everything: fracgear (editable) with the [test] extra, which holds [plot]
# (matplotlib, for the demo's figure), [fmu] (pythonfmu, pythonfmu3, fmpy, ziglang: the FMUs' build
# and `fmpy simulate`), [sweep] and the checkers build_fmu.py runs (fmu-manipulation-toolbox,
# libcosimpy), pytest and ruff; pip prints each package as it collects it. --no-compile: Python
# writes the bytecode of a module when it is first imported; compiling all of it at install time
# (8300 modules, plotly, pandas and scipy the most) took 23 of the 67 s of the install.
$(STAMP): pyproject.toml
	$(call stage,$(VENV): a Python environment with fracgear[test] (about 1 min))
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --no-compile -e ".[test]"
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
# `make fmus`: every FMU, the native ones with their Linux x86-64 binary (zig, glibc 2.17);
# `make fmus-all`: then the native FMUs again with the binaries for Windows x86-64, macOS x86-64 and
# arm64 and Linux aarch64 too (zig, two compilers at a time on 2 cores, a line per binary; measured
# 3 min when zig first builds the Windows C runtime into its cache, 42 s once it is there).
FMU_STAMP     := dist/.fmus-built
FMU_ALL_STAMP := dist/.fmus-all-built
FMU_DEPS  := build_fmu.py pyproject.toml tools/smoke_run.py $(shell find fmu_src -name "*.py" -o -name "*.c" -o -name "*.h" -o -name "*.cpp" -o -name "*.hpp" -o -name "*.patch" -o -name CMakeLists.txt)
BUILD_FMU := PYTHONUNBUFFERED=1 OPENBLAS_NUM_THREADS=1 $(PY) build_fmu.py --dest dist

$(FMU_STAMP): $(STAMP) $(FMU_DEPS)
	$(call stage,dist/: building and validating the FMUs for this machine (about 1 min))
	$(BUILD_FMU)
	touch $(FMU_STAMP)

fmus: $(FMU_STAMP)

$(FMU_ALL_STAMP): $(FMU_STAMP)
	$(call stage,dist/: the native FMUs with the binaries of all five platforms (zig))
	$(BUILD_FMU) --only native --cross
	touch $(FMU_ALL_STAMP)

fmus-all: $(FMU_ALL_STAMP)

# The default experiment through `fmpy simulate` with examples/demo_input.csv: summary + out/demo.png
demo: $(STAMP) $(FMU_STAMP)
	$(call stage,the default experiment through fmpy simulate (out/))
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
