"""Long runs: flat memory and no slowdown (benchmarks/long_run.py in a fresh process).

1e6 communication steps through the FMI 2.0 slave class in-process (fracgear.fmi and the memory
solver, without the pythonfmu bridge: ~25 µs a step) and 1e5 steps through the built FMU with
fmpy's FMU2Slave (~50-100 µs a step on a loaded machine), both with new torques every step and the
FMU state taken and restored every 1000 steps. The full 1e6-step FMU run is
`python benchmarks/long_run.py --via fmpy --steps 1000000`; docs/reliability.md reports its numbers.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, **{v: os.environ.get(v, "1") for v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS",
                                                               "MKL_NUM_THREADS")}}
MAX_GROWTH_MB = 20.0
MAX_DRIFT = 2.0     # mean time per step of the last 3 blocks / first 3 blocks (lenient: shared machine)


def long_run(fmu_dir, via, steps, block):
    env = dict(ENV, FRACGEAR_FMU_DIR=str(fmu_dir))
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "long_run.py"), "--via", via, "--steps",
                           str(steps), "--block", str(block), "--json"], capture_output=True, text=True,
                          env=env, cwd=str(ROOT), timeout=600)
    lines = [x for x in proc.stdout.splitlines() if x.startswith("{")]
    assert lines, proc.stdout[-2000:] + proc.stderr[-2000:]
    return json.loads(lines[-1])


@pytest.mark.slow
@pytest.mark.parametrize("via, steps, block", [("slave", 1_000_000, 100_000), ("fmpy", 100_000, 10_000)])
def test_long_run_memory_is_flat_and_steps_do_not_slow_down(fmu_dir, via, steps, block):
    r = long_run(fmu_dir, via, steps, block)
    print(json.dumps({k: r[k] for k in ("via", "steps", "seconds", "us_per_step_mean", "drift",
                                         "rss_baseline_mb", "hwm_end_mb", "rss_growth_mb")}))
    assert r["outputs_finite"]
    assert r["rss_growth_mb"] < MAX_GROWTH_MB, r["rss_trace_mb"]
    assert r["drift"] < MAX_DRIFT, r["us_per_step_blocks"]
