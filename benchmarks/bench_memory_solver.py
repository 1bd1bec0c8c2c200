#!/usr/bin/env python3
"""Memory solver over long runs: accuracy against tolerance, and cost per step.

    python benchmarks/bench_memory_solver.py [--quick | --smoke] [--out DIR]

accuracy: MemoryStepper.step over 1e5 steps (1 s) and, in the full mode, 1e6 steps (10 s at h = 1e-5
and 1 s at h = 1e-6) against tests/exact/ (residues + branch cut with the rigid mode in closed form;
matrix-exponential march for α ∈ {0, 1}); error = largest over θ, ω, δ, F of max|x − x_exact| /
max|x_exact| on 201 + 200 sampled points (every step of the first 2 ms and 200 more).
cost: µs per MemoryStepper.step (Table 1 and the extreme α case, tolerance 1e-6 and 1e-9), the
cases interleaved in one process, median of 5 runs of 20,000 steps; also the state size and the
entries of the two matrices of a step's matrix-vector products.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time

import _common  # noqa: F401  (sets BLAS threads)
import numpy as np
from _common import load_exact, log, machine_info, save

from fracgear import GearTrain, make_stepper

# extreme orders with a stiff first mesh: the slowest and the fastest kernel of the α range in one train
EXTREME = dict(alpha_1=0.97, alpha_2=0.05, c_1=2.5e9, c_alpha_1=3e4, c_alpha_2=1e9)
UNBALANCED = (100.0, 30.0, -200.0)
SPIN = "spin"     # ω0 = 1000 rad/s along the rigid mode + 0.3 rad/s on the middle shaft
CASES = {         # name: (parameters, torque, initial speed)
    "extreme α=(0.97,0.05), unbalanced": (EXTREME, UNBALANCED, None),
    "extreme, balanced": (EXTREME, "balanced", None),
    "extreme, unbalanced + spin": (EXTREME, UNBALANCED, SPIN),
    "Table 1, unbalanced": ({}, UNBALANCED, None),
    "α=(0.05,0.05)": (dict(alpha_1=0.05, alpha_2=0.05), UNBALANCED, None),
    "α=(0.3,0.8) + spin": (dict(alpha_1=0.3, alpha_2=0.8, c_alpha_2=4e5), UNBALANCED, SPIN),
    "α=(0,0) + spin": (dict(alpha_1=0.0, alpha_2=0.0), UNBALANCED, SPIN),
    "α=(0,1)": (dict(alpha_1=0.0, alpha_2=1.0, c_alpha_2=300.0), UNBALANCED, None),
}
RUNS = {"smoke": [(1e-5, 0.01)], "quick": [(1e-5, 1.0)], "full": [(1e-5, 1.0), (1e-5, 10.0), (1e-6, 1.0)]}
QUANTITIES = {"theta": slice(0, 3), "omega": slice(3, 6), "delta": slice(6, 8), "force": slice(8, 10)}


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
                err = {q: float(np.abs(out[:, sl] - ref[q]).max() / np.abs(ref[q]).max())
                       for q, sl in QUANTITIES.items()}
                rows.append({"case": name, "tolerance": tol, "h": h, "steps": n, "t_end": t_end, "errors": err,
                             "error": max(err.values()), "wall_s": wall})
                log(f"  {name:34s} tol {tol:.0e} h {h:.0e} {n:>8d} steps: error {max(err.values()):.1e} "
                    f"(δ {err['delta']:.1e}, F {err['force']:.1e}, θ {err['theta']:.1e}, ω {err['omega']:.1e})")
    return rows


def cost(mode):
    steps, repeats = (2000, 3) if mode == "smoke" else (20000, 5)
    tau = np.array(UNBALANCED)
    cases = [(name, kw, tol) for name, kw in (("Table 1", {}), ("extreme α=(0.97,0.05)", EXTREME))
             for tol in (1e-6, 1e-9)]
    times = {k: [] for k in range(len(cases))}
    for _ in range(repeats):                  # interleaved: a change in machine load hits every case
        for k, (_name, kw, tol) in enumerate(cases):
            st = make_stepper(GearTrain(**kw), tolerance=tol)
            st.step(1e-5, tau)                # builds the propagator
            t0 = time.perf_counter()
            for _j in range(steps):
                st.step(1e-5, tau)
            times[k].append((time.perf_counter() - t0) / steps * 1e6)
    rows = []
    for k, (name, kw, tol) in enumerate(cases):
        st = make_stepper(GearTrain(**kw), tolerance=tol)
        st.step(1e-5, tau)
        # the matrix entries a step multiplies: the modal form's output map LR (its state advances
        # elementwise), or the propagator P(h) and the output map L of the matrix-exponential path
        entries = st.LR.size if st.modal else st._P.size + st.L.size
        row = {"case": name, "tolerance": tol, "us_per_step": statistics.median(times[k]), "runs_us": times[k],
               "state_size": int(st.ne + 2), "matrix_entries": int(entries), "modal": bool(st.modal)}
        rows.append(row)
        log(f"  {name:22s} tol {tol:.0e}: {row['us_per_step']:.2f} µs/step (state {row['state_size']}, "
            f"{row['matrix_entries']} matrix entries)")
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--quick", action="store_true")
    g.add_argument("--smoke", action="store_true")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    mode = "smoke" if args.smoke else ("quick" if args.quick else "full")
    t_start = time.perf_counter()
    results = {"mode": mode, "machine": machine_info()}
    log(f"bench_memory_solver ({mode}): cost per step ...")
    results["cost"] = cost(mode)
    log("accuracy against the exact solution ...")
    results["accuracy"] = accuracy(load_exact(), mode)
    results["wall_time"] = time.perf_counter() - t_start
    path = save("memory_solver" if mode == "full" else f"memory_solver_{mode}", results, args.out)
    log(f"bench_memory_solver: {results['wall_time']:.0f} s, results in {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
