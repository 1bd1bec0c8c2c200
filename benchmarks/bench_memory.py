#!/usr/bin/env python3
"""Peak resident memory over 1e6 steps: the memory solver and the FMU stay flat.

    python benchmarks/bench_memory.py [--quick | --smoke] [--fmu dist/GearTransmission.fmu]

Each case runs in a fresh Python process and steps the Table 1 train (balanced load, h = 1 µs,
so 1e6 steps are 1 s of operation) without keeping the outputs; it samples the resident set size
(VmRSS) ten times along the run and reports the RSS after set-up, the largest sample and the peak
(ru_maxrss). Cases: `library` (fracgear MemoryStepper.step) and `fmu` (GearTransmission.fmu through
fmpy's FMU2Slave: setReal + doStep + getReal). For contrast, `simulate` keeps its result arrays
(11 floats of output and 3 of torque per step: ~112 MB at 1e6 steps, by design).
"""
from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
MODES = {"full": 1_000_000, "quick": 200_000, "smoke": 20_000}
H = 1e-6


def rss_mb() -> float:
    """Resident set size of this process (MB)."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


TAU = (100.0, 0.0, -100.0 * (72 / 51) * (73 / 19))


def child(case: str, n: int, h: float, fmu_path: str) -> None:
    """One case in this (fresh) process; prints its result as one JSON line."""
    samples = []
    every = max(1, n // 10)
    if case in ("library", "simulate"):
        import numpy as np

        from fracgear import GearTrain, make_stepper, simulate
        train = GearTrain()
        if case == "simulate":
            simulate(train, 100 * h, h, *TAU)          # warm-up (imports, kernels)
            base = rss_mb()
            t0 = time.perf_counter()
            _kept = simulate(train, n * h, h, *TAU)   # kept: its result arrays count in the sample
            wall = time.perf_counter() - t0
            samples.append((n, rss_mb()))
        else:
            st = make_stepper(train, "memory")
            tau = np.array(TAU)
            st.step(h, tau)
            base = rss_mb()
            t0 = time.perf_counter()
            for k in range(1, n + 1):
                st.step(h, tau)
                if k % every == 0:
                    samples.append((k, rss_mb()))
            wall = time.perf_counter() - t0
    else:
        import shutil

        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave
        md = read_model_description(fmu_path)
        d = extract(fmu_path)
        vrs = {v.name: v.valueReference for v in md.modelVariables}
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier,
                        instanceName="mem")
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        ins = [vrs[k] for k in ("tau_in", "tau_mid", "tau_out")]
        outs = [vrs[k] for k in ("theta_in", "theta_mid", "theta_out", "omega_in", "omega_mid", "omega_out",
                                 "delta_1", "delta_2", "F_mesh_1", "F_mesh_2")]
        tau = list(TAU)
        fmu.setReal(ins, tau)
        fmu.doStep(0.0, h)
        fmu.getReal(outs)
        base = rss_mb()
        t0 = time.perf_counter()
        t = h
        for k in range(1, n + 1):
            fmu.setReal(ins, tau)
            fmu.doStep(t, h)
            fmu.getReal(outs)
            t += h
            if k % every == 0:
                samples.append((k, rss_mb()))
        wall = time.perf_counter() - t0
        fmu.terminate()
        fmu.freeInstance()
        shutil.rmtree(d, ignore_errors=True)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(json.dumps({"case": case, "steps": n, "h": h, "rss_after_setup_MB": base, "samples": samples,
                      "rss_max_sample_MB": max(s for _, s in samples), "peak_rss_MB": peak, "wall_s": wall}),
          flush=True)


def run_case(case: str, n: int, fmu: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    proc = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--child", case, str(n), repr(H), str(fmu)],
                          capture_output=True, text=True, env=env, cwd=str(ROOT), timeout=3600)
    if proc.returncode != 0:
        raise RuntimeError(f"memory case {case} failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    from _common import finish, fmu_bench_arguments, log, machine_info
    args, mode = fmu_bench_arguments(__doc__, argv, cases="library,fmu,simulate")
    n = MODES[mode]
    t_start = time.perf_counter()
    results = {"mode": mode, "machine": machine_info(), "steps": n, "h": H, "cases": {}}
    for case in args.cases.split(","):
        if case == "fmu" and not args.fmu.exists():
            log(f"  fmu: {args.fmu} does not exist, skipped (make fmus)")
            continue
        r = run_case(case, n, args.fmu.resolve())
        r["growth_MB"] = r["rss_max_sample_MB"] - r["rss_after_setup_MB"]
        results["cases"][case] = r
        log(f"  {case:9s} {n} steps: RSS after set-up {r['rss_after_setup_MB']:.1f} MB, largest sample "
            f"{r['rss_max_sample_MB']:.1f} MB (growth {r['growth_MB']:+.2f} MB), peak {r['peak_rss_MB']:.1f} MB, "
            f"{r['wall_s']:.1f} s")
    return finish("bench_memory", "memory", mode, results, args.out, t_start)


if __name__ == "__main__":
    if sys.argv[1:2] == ["--child"]:      # one case in a fresh process (run_case)
        for v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ.setdefault(v, "1")
        child(sys.argv[2], int(sys.argv[3]), float(sys.argv[4]), sys.argv[5])
    else:
        sys.exit(main())
