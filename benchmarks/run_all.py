#!/usr/bin/env python3
"""Run every benchmark, then write the report (what `make bench` does).

    python benchmarks/run_all.py            # the full run (below); updates docs/performance.md
    python benchmarks/run_all.py --quick    # short runs; report in benchmarks/results/report_quick.md
    python benchmarks/run_all.py --smoke    # seconds; what tests/test_benchmarks.py runs

The full run: solvers, FMU and memory (~15 min on 2 shared cores), the memory solver over long runs
(184 s), then the sweep, the native FMU and the nonlinear mesh. The quick run: 65 s on an idle 2-core
machine for all but the mesh benchmark, whose quick mode takes 14 s.

Each script runs in its own process (the FMU benchmark must load the FMU's bundled library before
anything imports fracgear). Options: --fmu PATH (default dist/GearTransmission.fmu), --out DIR.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--quick", action="store_true")
    g.add_argument("--smoke", action="store_true")
    ap.add_argument("--fmu", type=Path, default=ROOT / "dist" / "GearTransmission.fmu")
    ap.add_argument("--out", type=Path, default=HERE / "results", help="results folder")
    ap.add_argument("--only", default="solvers,steps,fmu,memory,memory_solver,sweep,native,mesh",
                    help="comma-separated subset")
    args = ap.parse_args(argv)
    mode = ["--smoke"] if args.smoke else (["--quick"] if args.quick else [])
    name = "smoke" if args.smoke else ("quick" if args.quick else "full")
    env = {**os.environ, **{v: os.environ.get(v, "1") for v in
                            ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}}
    env.pop("PYTHONPATH", None)
    scripts = {"solvers": ["bench_solvers.py"], "steps": ["bench_steps.py"],
               "fmu": ["bench_fmu.py", "--fmu", str(args.fmu)],
               "memory": ["bench_memory.py", "--fmu", str(args.fmu)],
               "memory_solver": ["bench_memory_solver.py"], "sweep": ["bench_sweep.py"], "native": ["bench_native.py"],
               "mesh": ["bench_mesh.py"]}
    t0 = time.perf_counter()
    failed = []
    for key in args.only.split(","):
        cmd = [sys.executable, str(HERE / scripts[key][0]), *scripts[key][1:], *mode, "--out", str(args.out)]
        print(f"== {' '.join(cmd[1:])}", flush=True)
        if subprocess.run(cmd, env=env, cwd=ROOT).returncode != 0:
            failed.append(key)
    report = [sys.executable, str(HERE / "report.py"), "--mode", name, "--results", str(args.out)]
    if subprocess.run(report, env=env, cwd=ROOT).returncode != 0:
        failed.append("report")
    print(f"run_all ({name}): {time.perf_counter() - t0:.0f} s" + (f"; FAILED: {', '.join(failed)}" if failed else ""),
          flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
