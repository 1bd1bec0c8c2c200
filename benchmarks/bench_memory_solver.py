#!/usr/bin/env python3
"""Memory solver after issue 14: accuracy against tolerance over long runs, and cost per step vs before.

    python benchmarks/bench_memory_solver.py [--quick | --smoke] [--old-rev bfc6685] [--out DIR]

accuracy: MemoryStepper.step over 1e5 steps (1 s) and, in the full mode, 1e6 steps (10 s at h = 1e-5
and 1 s at h = 1e-6) against tests/exact/ (residues + branch cut with the rigid mode in closed form;
matrix-exponential march for α ∈ {0, 1}); error = largest over θ, ω, δ, F of max|x − x_exact| /
max|x_exact| on 201 + 200 sampled points (every step of the first 2 ms and 200 more).
cost: µs per MemoryStepper.step for the current formulation and for the one before issue 14 (the
package files of `--old-rev`, taken with `git show` into a temporary package, never into fracgear),
interleaved in one process, median of 5 runs of 20,000 steps; also the state size.
"""
from __future__ import annotations

import argparse
import importlib.util
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import _common  # noqa: F401  (sets BLAS threads)
import numpy as np
from _common import ROOT, load_exact, log, machine_info, save

from fracgear import GearTrain, make_stepper

ISSUE = dict(alpha_1=0.97, alpha_2=0.05, c_1=2.5e9, c_alpha_1=3e4, c_alpha_2=1e9)
UNBALANCED = (100.0, 30.0, -200.0)
SPIN = "spin"     # ω0 = 1000 rad/s along the rigid mode + 0.3 rad/s on the middle shaft
CASES = {         # name: (parameters, torque, initial speed)
    "issue α=(0.97,0.05), unbalanced": (ISSUE, UNBALANCED, None),
    "issue, balanced": (ISSUE, "balanced", None),
    "issue, unbalanced + spin": (ISSUE, UNBALANCED, SPIN),
    "Table 1, unbalanced": ({}, UNBALANCED, None),
    "α=(0.05,0.05)": (dict(alpha_1=0.05, alpha_2=0.05), UNBALANCED, None),
    "α=(0.3,0.8) + spin": (dict(alpha_1=0.3, alpha_2=0.8, c_alpha_2=4e5), UNBALANCED, SPIN),
    "α=(0,0) + spin": (dict(alpha_1=0.0, alpha_2=0.0), UNBALANCED, SPIN),
    "α=(0,1)": (dict(alpha_1=0.0, alpha_2=1.0, c_alpha_2=300.0), UNBALANCED, None),
}
RUNS = {"smoke": [(1e-5, 0.01)], "quick": [(1e-5, 1.0)], "full": [(1e-5, 1.0), (1e-5, 10.0), (1e-6, 1.0)]}
QUANTITIES = {"theta": slice(0, 3), "omega": slice(3, 6), "delta": slice(6, 8), "force": slice(8, 10)}


def old_package(rev: str):
    """The package modules of `rev` (kernels, steppers, train, series) as a temporary package."""
    folder = Path(tempfile.mkdtemp(prefix="fracgear_old_")) / "fracgear_old"
    folder.mkdir()
    (folder / "__init__.py").write_text("")
    for name in ("kernels", "steppers", "train", "series"):
        text = subprocess.run(["git", "show", f"{rev}:fmu_src/fracgear/{name}.py"], cwd=ROOT, check=True,
                              capture_output=True, text=True).stdout
        (folder / f"{name}.py").write_text(text)
    spec = importlib.util.spec_from_file_location("fracgear_old", folder / "__init__.py",
                                                  submodule_search_locations=[str(folder)])
    pkg = importlib.util.module_from_spec(spec)
    sys.modules["fracgear_old"] = pkg
    spec.loader.exec_module(pkg)
    import fracgear_old.steppers as steppers  # noqa: E402  (registered just above)
    import fracgear_old.train as train
    return train.GearTrain, steppers.make_stepper


def case_setup(kw, tau, init):
    train = GearTrain(**kw)
    if tau == "balanced":
        tau = (100.0, 0.0, -100.0 * train.ratios[2])
    omega0 = 1000.0 * train.rigid_mode + np.array([0.0, 0.3, 0.0]) if init == SPIN else np.zeros(3)
    return train, np.array(tau), omega0


def accuracy(exact, mode):
    rows = []
    for h, t_end in RUNS[mode]:
        n = int(round(t_end / h))
        samples = np.unique(np.concatenate([np.arange(min(200, n) + 1), np.linspace(0, n, 201).round()])).astype(int)
        for name, (kw, tau, init) in CASES.items():
            train, tau, omega0 = case_setup(kw, tau, init)
            J = [train.J_1, train.J_2, train.J_3, train.J_4]
            ref = exact.train_response(J, train.base_radii, train.stiffnesses, train.c_alphas, train.alphas,
                                       samples * h, [(0.0, tau)], omega0=omega0)
            for tol in (1e-6, 1e-9):
                st = make_stepper(train, tolerance=tol, omega0=omega0)
                out, j, want = np.empty((samples.size, 10)), 1, set(samples.tolist())
                out[0] = st.outputs
                t0 = time.perf_counter()
                for k in range(1, n + 1):
                    st.step(h, tau)
                    if k in want:
                        out[j] = st.outputs
                        j += 1
                wall = time.perf_counter() - t0
                err = {q: float(np.abs(out[:, sl] - ref[q]).max() / np.abs(ref[q]).max()) for q, sl in QUANTITIES.items()}
                rows.append({"case": name, "tolerance": tol, "h": h, "steps": n, "t_end": t_end, "errors": err,
                             "error": max(err.values()), "wall_s": wall})
                log(f"  {name:34s} tol {tol:.0e} h {h:.0e} {n:>8d} steps: error {max(err.values()):.1e} "
                    f"(δ {err['delta']:.1e}, F {err['force']:.1e}, θ {err['theta']:.1e}, ω {err['omega']:.1e})")
    return rows


def cost(mode, old_rev):
    OldTrain, old_make = old_package(old_rev)
    steps, repeats = (2000, 3) if mode == "smoke" else (20000, 5)
    rows = []
    for name, kw in (("Table 1", {}), ("issue α=(0.97,0.05)", ISSUE)):
        for tol in (1e-6, 1e-9):
            tau = np.array(UNBALANCED)
            makers = {"new": lambda: make_stepper(GearTrain(**kw), tolerance=tol),
                      "old": lambda: old_make(OldTrain(**kw), tolerance=tol)}
            times = {k: [] for k in makers}
            for _ in range(repeats):          # interleaved: a change in machine load hits both
                for key, mk in makers.items():
                    st = mk()
                    st.step(1e-5, tau)        # builds the propagator
                    t0 = time.perf_counter()
                    for _k in range(steps):
                        st.step(1e-5, tau)
                    times[key].append((time.perf_counter() - t0) / steps * 1e6)
            new, old = make_stepper(GearTrain(**kw), tolerance=tol), old_make(OldTrain(**kw), tolerance=tol)
            row = {"case": name, "tolerance": tol,
                   "us_per_step": {k: statistics.median(v) for k, v in times.items()},
                   "state_size": {"new": int(new.ne + 2), "old": int(old.n + 1)}}
            new.step(1e-5, tau)
            old.step(1e-5, tau)
            # entries of the two matrices of a step's matrix-vector products
            row["matrix_entries"] = {"new": int(new._P.size + new.L.size), "old": int(old._P.size + old._LP.size)}
            rows.append(row)
            log(f"  {name:22s} tol {tol:.0e}: new {row['us_per_step']['new']:.2f} µs/step (state {row['state_size']['new']}), "
                f"old {row['us_per_step']['old']:.2f} µs/step (state {row['state_size']['old']})")
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--quick", action="store_true")
    g.add_argument("--smoke", action="store_true")
    ap.add_argument("--old-rev", default="bfc6685", help="git revision of the formulation before issue 14")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    mode = "smoke" if args.smoke else ("quick" if args.quick else "full")
    t_start = time.perf_counter()
    results = {"mode": mode, "machine": machine_info(), "old_rev": args.old_rev}
    log(f"bench_memory_solver ({mode}): cost per step, new vs {args.old_rev} ...")
    results["cost"] = cost(mode, args.old_rev)
    log("accuracy against the exact solution ...")
    results["accuracy"] = accuracy(load_exact(), mode)
    results["wall_time"] = time.perf_counter() - t_start
    path = save("memory_solver" if mode == "full" else f"memory_solver_{mode}", results, args.out)
    log(f"bench_memory_solver: {results['wall_time']:.0f} s, results in {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
