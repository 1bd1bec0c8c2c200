#!/usr/bin/env python3
"""Cost of a step of the library's linear memory solver: at a fixed step size, at a new step size
every step (a variable-step master), at an importer's step sizes, and inside `simulate`.

    python benchmarks/bench_steps.py [--quick | --smoke] [--out DIR]

Table 1 train, balanced load τ = (100, 0, −100·i) N·m, h = 1e-5 s. Two steppers in one process are
stepped in alternating blocks of B steps, R rounds: one with h fixed, one with a new h every step
(h·(1 + 0.37·u_k), u_k a fixed pseudo-random sequence in [0, 1), never repeating a value); the
cost per step is the median over the rounds and the ratio that of the medians (target: a new step
size ≤ 3× a fixed one). Two more steppers in the same rounds take the torques as a list, as the FMUs
pass them: one at the fixed h, one at an importer's h = t_{k+1} − t_k with t_k = k·h (as fmpy computes
it: a few values that differ in the last digits). `simulate` of N steps gives the cost per step of
the library driver (median of three runs). Results: benchmarks/results/steps.json (steps_quick.json,
steps_smoke.json).
"""
from __future__ import annotations

import statistics
import sys
import time

import numpy as np
from _common import finish, fmu_bench_arguments, log, machine_info

from fracgear import GearTrain, make_stepper, simulate

MODES = {"full": (300, 30, 100_000), "quick": (300, 10, 20_000), "smoke": (100, 3, 2_000)}   # B, R, N
H = 1e-5


def step_costs(block: int, rounds: int) -> dict:
    train = GearTrain()
    ratio = float(train.base_radii[1] * train.base_radii[3] / (train.base_radii[0] * train.base_radii[2]))
    tau = np.array([100.0, 0.0, -100.0 * ratio])
    listed = tau.tolist()
    fixed, varying, fixed_list, importer = (make_stepper(train) for _ in range(4))
    for _ in range(100):
        for st in (fixed, varying, fixed_list, importer):
            st.step(H, tau)
    t_importer = (np.arange(rounds * block + 1) * H).tolist()
    k = 0
    t_fixed, t_new, t_list, t_imp = [], [], [], []
    for _ in range(rounds):
        t0 = time.process_time()
        for _ in range(block):
            fixed.step(H, tau)
        t1 = time.process_time()
        for _ in range(block):
            varying.step(H * (1.0 + 0.37 * ((k * 7919) % 1000) / 1000 + 1e-12 * k), tau)
            k += 1
        t2 = time.process_time()
        for _ in range(block):
            fixed_list.step(H, listed)
        t3 = time.process_time()
        for j in range(k - block, k):
            importer.step(t_importer[j + 1] - t_importer[j], listed)
        t4 = time.process_time()
        for times, dt in ((t_fixed, t1 - t0), (t_new, t2 - t1), (t_list, t3 - t2), (t_imp, t4 - t3)):
            times.append(dt / block)
    return {"fixed_step_us": 1e6 * statistics.median(t_fixed), "new_h_step_us": 1e6 * statistics.median(t_new),
            "new_h_ratio": statistics.median(t_new) / statistics.median(t_fixed),
            "new_h_ratio_per_round": [n / f for n, f in zip(t_new, t_fixed)],
            "fixed_list_step_us": 1e6 * statistics.median(t_list), "importer_h_step_us": 1e6 * statistics.median(t_imp),
            "importer_h_ratio": statistics.median(t_imp) / statistics.median(t_list),
            "importer_h_values": len(set(np.diff(t_importer).tolist())), "modal": bool(fixed.modal),
            "modal_condition": fixed.modal_condition, "block": block, "rounds": rounds}


def simulate_cost(n: int) -> dict:
    """simulate of n steps without the energy outputs (the default) and with them (energy=True), alternating."""
    train = GearTrain()
    simulate(train, 100 * H, H, 100.0, 0.0, -258.4)
    times = {True: [], False: []}
    for _ in range(3):
        for energy in (True, False):
            t0 = time.process_time()
            simulate(train, n * H, H, 100.0, 0.0, -258.4, energy=energy)
            times[energy].append(time.process_time() - t0)
    with_e, without = statistics.median(times[True]), statistics.median(times[False])
    return {"steps": n, "cpu_s": with_e, "per_step_us": 1e6 * with_e / n,
            "cpu_s_no_energy": without, "per_step_us_no_energy": 1e6 * without / n}


def main(argv=None) -> int:
    t_start = time.perf_counter()
    args, mode = fmu_bench_arguments(__doc__, argv)
    block, rounds, n = MODES[mode]
    results = {"machine": machine_info(), "mode": mode, "h": H}
    results["stepper"] = step_costs(block, rounds)
    s = results["stepper"]
    log(f"stepper: fixed h {s['fixed_step_us']:.1f} us, new h every step {s['new_h_step_us']:.1f} us "
        f"({s['new_h_ratio']:.2f}x); torques as a list: fixed h {s['fixed_list_step_us']:.1f} us, an importer's h "
        f"{s['importer_h_step_us']:.1f} us ({s['importer_h_ratio']:.2f}x)")
    results["simulate"] = simulate_cost(n)
    sim = results["simulate"]
    log(f"simulate: {n} steps {sim['cpu_s']:.3f} s CPU ({sim['per_step_us']:.2f} us/step), without the energy "
        f"outputs {sim['cpu_s_no_energy']:.3f} s ({sim['per_step_us_no_energy']:.2f} us/step)")
    return finish("bench_steps", "steps", mode, results, args.out, t_start)


if __name__ == "__main__":
    sys.exit(main())
