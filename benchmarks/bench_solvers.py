#!/usr/bin/env python3
"""Error against the exact solution versus wall time: memory, modal, reference and pycaputo.

    python benchmarks/bench_solvers.py            # full run (N = 1e3 ... 1e6), ~10 min on 2 shared cores
    python benchmarks/bench_solvers.py --quick    # N up to 1e5 with small caps, ~2 min
    python benchmarks/bench_solvers.py --smoke    # N = 1e3 only, a few seconds (tests/test_benchmarks.py)

Two problems, each over T = 2 ms from rest with a torque step at t = 0 (the O(N^2) methods need
small steps to get anywhere near 1e-6, so the interval is short: ~11 periods of the 5.6 kHz mode):

- "oscillator": one fractional modal oscillator ξ'' + a·D^α ξ + b·ξ = f, the 5.6 kHz mode of Table 1
  (α = 0.5, b = ω_1², a = (cα/c)·ω_1²). The fracgear solvers run the *whole train* loaded with
  τ = f·M·φ_1, which excites that mode alone (ξ = φ_1ᵀ M θ); pycaputo solves the scalar equation
  (3 components). Exact: tests/exact/ single_mode (residues + branch cut).
- "train": the 3-DOF Table 1 train under a balanced load step τ = (100, 0, −100·i) N·m.
  Exact: tests/exact/ train_response (residues + branch cut); error = the largest over θ, ω, δ, F
  of max|x − x_exact| / max|x_exact| on 1001 points of the grid.

pycaputo (0.10.3) solves systems D^{α_k} y_k = f_k(t, y) with one Caputo order per component
(orders ≤ 1 here). Second-order terms are split as in Diethelm's multi-order reduction:
    ξ:  D^α ξ = u,   D^{1−α} u = v,   v' = f − a·u − b·ξ          (u = D^α ξ, v = ξ')
    train: D^{α_i} δ_i = u_i,  D^{1−α_i} u_i = (Gᵀω)_i,  M ω' = τ − G(c δ + cα u),  θ_in' = ω_in
(D^{1−α} D^α δ = δ' because D^α δ vanishes at t = 0 for a relaxed element). Two of its methods:
PECE (Diethelm's predictor-corrector) with `PECE.corrector_iterations_from_order(α)` = 2 corrector
passes, and the implicit Trapezoidal rule, whose implicit equation — linear here — is solved
exactly by overriding `solve` (the documented hook), rather than by scipy's root finder.

Runs that would exceed the per-run cap (full mode: 120 s for the O(N²) methods, 15 s for modal,
60 s for memory; predicted from the previous N with the method's known growth, N for
memory/modal, N² for reference/pycaputo) are not run (but every method gets two N); their time and error are
extrapolated from the measured ones (time: a·N + b·N² fit; error: the last measured log-log slope)
and flagged "extrapolated" in the results. Also measured: the time ratio of `simulate` with 1e5
vs 1e4 steps of the memory solver (interleaved runs, median), the linear-scaling criterion.
"""
from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from dataclasses import dataclass

import _common  # noqa: F401  (sets BLAS threads)
import numpy as np
from _common import finish, load_exact, log, machine_info, timed

from fracgear import GearTrain, simulate

T_END = 2e-3
N_SAMPLES = 1000          # error evaluated on t_j = j·T/1000 (every N is a multiple of 1000)
F_OSC = 1.0               # modal load of the oscillator (the errors are relative)
LIB_METHODS = ("memory", "memory_tol1e-9", "modal", "reference")
PYCAPUTO_METHODS = ("pycaputo_PECE", "pycaputo_Trapezoidal")
GROWTH = {"memory": 1, "memory_tol1e-9": 1, "modal": 1, "reference": 2,
          "pycaputo_PECE": 2, "pycaputo_Trapezoidal": 2}

MODES = {
    #        N grid                                              cap per run (s) by method kind, repeats budget (s)
    "full": dict(ns=(1000, 3000, 10000, 30000, 100000, 300000, 1000000),
                 cap={"linear": 60.0, "modal": 15.0, "quadratic": 120.0}, budget=12.0, scaling_repeats=5,
                 min_points=2),
    "quick": dict(ns=(1000, 3000, 10000, 30000, 100000),
                  cap={"linear": 10.0, "modal": 4.0, "quadratic": 8.0}, budget=3.0, scaling_repeats=3,
                  min_points=2),
    "smoke": dict(ns=(1000,), cap={"linear": 2.0, "modal": 2.0, "quadratic": 2.0}, budget=0.0,
                  scaling_repeats=1, min_points=1),
}


# ------------------------------------------------------------------------------ problems
@dataclass
class Problem:
    name: str
    train: GearTrain
    tau: np.ndarray           # torque step at t = 0 (N·m)
    times: np.ndarray         # sample times
    exact: dict               # exact values at the sample times
    description: str

    def error(self, out: dict) -> float:
        """Largest relative error over the compared quantities (each relative to its max |exact|)."""
        return max(float(np.abs(out[k] - v).max() / np.abs(v).max()) for k, v in self.exact.items())


def make_problems(exact) -> dict[str, Problem]:
    train = GearTrain()
    times = np.linspace(0.0, T_END, N_SAMPLES + 1)
    M = train.mass_matrix
    phi1 = train.mode_shapes[:, 1]
    a, b = float(train.modal_omega_alpha2[1]), float(train.modal_omega2[1])
    ex = exact.single_mode(times, train.alpha_1, a, b, f_steps=[(0.0, F_OSC)])
    osc = Problem("oscillator", train, F_OSC * (M @ phi1), times, {"xi": ex["xi"], "xidot": ex["xidot"]},
                  f"ξ'' + a D^α ξ + b ξ = {F_OSC:g}, α = {train.alpha_1}, a = {a:.6g}, b = {b:.6g} "
                  f"(mode 1 of Table 1, {math.sqrt(b) / 2 / math.pi:.1f} Hz), T = {T_END * 1e3:g} ms")
    osc.a, osc.b, osc.alpha, osc.phi1 = a, b, train.alpha_1, phi1
    tau = np.array([100.0, 0.0, -100.0 * train.ratios[2]])
    J = [train.J_1, train.J_2, train.J_3, train.J_4]
    ex = exact.train_response(J, train.base_radii, train.stiffnesses, train.c_alphas, train.alphas,
                              times, [(0.0, tau)])
    tr = Problem("train", train, tau, times, {k: ex[k] for k in ("theta", "omega", "delta", "force")},
                 f"Table 1 train, balanced load step τ = ({tau[0]:g}, {tau[1]:g}, {tau[2]:.4g}) N·m, "
                 f"T = {T_END * 1e3:g} ms")
    return {"oscillator": osc, "train": tr}


# ------------------------------------------------------------------------------ fracgear
def run_fracgear(problem: Problem, method: str, n: int) -> dict:
    solver, tol = {"memory": ("memory", 1e-6), "memory_tol1e-9": ("memory", 1e-9),
                   "modal": ("modal", 1e-6), "reference": ("reference", 1e-6)}[method]
    res = simulate(problem.train, T_END, T_END / n, *problem.tau, solver=solver, tolerance=tol)
    idx = np.arange(N_SAMPLES + 1) * (n // N_SAMPLES)
    if problem.name == "oscillator":
        w = problem.train.mass_matrix @ problem.phi1
        return {"xi": res.theta[idx] @ w, "xidot": res.omega[idx] @ w}
    return {"theta": res.theta[idx], "omega": res.omega[idx], "delta": res.delta[idx], "force": res.force[idx]}


# ------------------------------------------------------------------------------ pycaputo
def _pycaputo_system(problem: Problem):
    """(orders, A, g, outputs(Y) -> dict) of the linear multi-order system D^{α_k} y_k = (A y + g)_k."""
    if problem.name == "oscillator":
        al, a, b = problem.alpha, problem.a, problem.b
        A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-b, -a, 0.0]])
        g = np.array([0.0, 0.0, F_OSC])
        return (al, 1.0 - al, 1.0), A, g, lambda Y: {"xi": Y[:, 0], "xidot": Y[:, 2]}
    tr = problem.train
    G, r = tr.mesh_vectors, tr.base_radii
    c, ca, al = tr.stiffnesses, tr.c_alphas, tr.alphas
    Minv = 1.0 / np.diag(tr.mass_matrix)
    A = np.zeros((8, 8))              # y = (δ1, δ2, u1, u2, ω_in, ω_mid, ω_out, θ_in)
    A[0:2, 2:4] = np.eye(2)
    A[2:4, 4:7] = G.T
    A[4:7, 0:2] = -Minv[:, None] * G * c
    A[4:7, 2:4] = -Minv[:, None] * G * ca
    A[7, 4] = 1.0
    g = np.zeros(8)
    g[4:7] = Minv * problem.tau

    def outputs(Y):
        delta, u, omega, th_in = Y[:, 0:2], Y[:, 2:4], Y[:, 4:7], Y[:, 7]
        th_mid = (r[0] * th_in - delta[:, 0]) / r[1]
        th_out = (r[2] * th_mid - delta[:, 1]) / r[3]
        return {"theta": np.column_stack([th_in, th_mid, th_out]), "omega": omega, "delta": delta,
                "force": c * delta + ca * u}
    orders = (al[0], al[1], 1.0 - al[0], 1.0 - al[1], 1.0, 1.0, 1.0, 1.0)
    return orders, A, g, outputs


def run_pycaputo(problem: Problem, method: str, n: int) -> dict:
    from dataclasses import dataclass as _dc

    from pycaputo.controller import make_fixed_controller
    from pycaputo.derivatives import CaputoDerivative
    from pycaputo.events import StepAccepted
    from pycaputo.fode import caputo
    from pycaputo.stepping import evolve

    orders, A, g, outputs = _pycaputo_system(problem)
    size = len(orders)
    eye = np.eye(size)

    def source(t, y):
        return A @ y + g

    ds = tuple(CaputoDerivative(float(o)) for o in orders)
    h = T_END / n
    control = make_fixed_controller(h, tstart=0.0, nsteps=n)
    y0 = (np.zeros(size),)
    if method == "pycaputo_PECE":
        m = caputo.PECE(ds=ds, control=control, source=source, y0=y0,
                        corrector_iterations=caputo.PECE.corrector_iterations_from_order(min(orders)))
    else:
        @_dc(frozen=True)
        class LinearTrapezoidal(caputo.Trapezoidal):
            def solve(self, t, y0, c, r):   # y = c ⊙ (A y + g) + r, linear: solve it exactly
                return np.linalg.solve(eye - c[:, None] * A, r + c * g)
        m = LinearTrapezoidal(ds=ds, control=control, source=source, y0=y0, source_jac=lambda t, y: A)
    stride = n // N_SAMPLES
    Y = np.empty((N_SAMPLES + 1, size))
    for ev in evolve(m, dtinit=h):
        if isinstance(ev, StepAccepted) and ev.iteration % stride == 0:
            Y[ev.iteration // stride] = ev.y
    return outputs(Y)


def pycaputo_available() -> bool:
    try:
        import pycaputo  # noqa: F401
        return True
    except ImportError:
        return False


# ------------------------------------------------------------------------------ driver
def _kind(method):
    return "modal" if method == "modal" else ("linear" if GROWTH[method] == 1 else "quadratic")


def measure(problem: Problem, method: str, mode: dict) -> list[dict]:
    run = run_pycaputo if method.startswith("pycaputo") else run_fracgear
    cap, budget, p = mode["cap"][_kind(method)], mode["budget"], GROWTH[method]
    rows, last = [], None
    for n in mode["ns"]:
        if last is not None and len(rows) >= mode["min_points"]:   # at least min_points measured
            predicted = last["time"] * (n / last["n"]) ** p
            if predicted > cap:
                break
        t, out = timed(run, problem, method, n)
        times = [t]
        while sum(times) + t <= budget and len(times) < 5:
            times.append(timed(run, problem, method, n)[0])
        err = problem.error(out)
        last = {"n": n, "time": statistics.median(times), "times": times, "error": err, "measured": True}
        rows.append(last)
        log(f"  {problem.name:10s} {method:22s} N={n:>8d}  {last['time']:9.3f} s  (runs {len(times)})  "
            f"error {err:.2e}")
    return rows


def extrapolate(rows: list[dict], method: str, ns) -> list[dict]:
    """Add extrapolated rows for the N that were not run."""
    done = {r["n"] for r in rows}
    todo = [n for n in ns if n not in done and n > max(done)]
    if not todo or not rows:
        return rows
    x = np.array([r["n"] for r in rows], float)
    y = np.array([r["time"] for r in rows])
    if GROWTH[method] == 2 and len(rows) >= 2:
        coef, *_ = np.linalg.lstsq(np.column_stack([x, x * x]) / y[:, None], np.ones_like(y), rcond=None)
        coef = np.maximum(coef, 0.0)   # relative least squares, non-negative terms
        if coef[1] == 0:
            coef[1] = y[-1] / x[-1] ** 2
        tfun = lambda n: coef[0] * n + coef[1] * n * n  # noqa: E731
    elif GROWTH[method] == 2:
        tfun = lambda n: y[-1] * (n / x[-1]) ** 2  # noqa: E731
    else:
        tfun = lambda n: y[-1] * n / x[-1]  # noqa: E731
    if len(rows) >= 2 and rows[-1]["error"] < rows[-2]["error"]:
        slope = math.log(rows[-1]["error"] / rows[-2]["error"]) / math.log(x[-1] / x[-2])
    else:
        slope = 0.0
    out = list(rows)
    for n in todo:
        out.append({"n": n, "time": float(tfun(n)), "error": float(rows[-1]["error"] * (n / x[-1]) ** slope),
                    "measured": False, "error_slope": slope})
    return out


def time_to_error(rows: list[dict], target: float):
    """(time, N, measured) of the cheapest run reaching `target`, interpolating in log-log; None if never."""
    pts = sorted(rows, key=lambda r: r["n"])
    for i, r in enumerate(pts):
        if r["error"] <= target:
            if i == 0:
                return {"time": r["time"], "n": r["n"], "measured": r["measured"], "interpolated": False}
            q = pts[i - 1]
            f = math.log(q["error"] / target) / math.log(q["error"] / r["error"])
            n = math.exp(math.log(q["n"]) + f * math.log(r["n"] / q["n"]))
            t = math.exp(math.log(q["time"]) + f * math.log(r["time"] / q["time"]))
            return {"time": t, "n": n, "measured": r["measured"] and q["measured"], "interpolated": True}
    # beyond the grid: continue the last error slope (O(N^2) time)
    last = pts[-1]
    slope = last.get("error_slope")
    if slope is None and len(pts) >= 2 and pts[-1]["error"] < pts[-2]["error"]:
        slope = math.log(pts[-1]["error"] / pts[-2]["error"]) / math.log(pts[-1]["n"] / pts[-2]["n"])
    if not slope or slope >= 0:
        return None
    n = last["n"] * (target / last["error"]) ** (1.0 / slope)
    return {"time": last["time"] * (n / last["n"]) ** 2, "n": n, "measured": False, "interpolated": True}


def scaling(mode: dict) -> dict:
    """simulate(memory) with 1e4 and 1e5 steps of 1 µs, interleaved; ratio of the medians."""
    train, tau = GearTrain(), (100.0, 0.0, -100.0 * GearTrain().ratios[2])
    h = 1e-6
    ns = (10000, 100000) if mode["scaling_repeats"] > 1 else (1000, 10000)
    times = {n: [] for n in ns}
    for _ in range(mode["scaling_repeats"]):
        for n in ns:
            times[n].append(timed(simulate, train, n * h, h, *tau)[0])
    med = {n: statistics.median(v) for n, v in times.items()}
    ratio = med[ns[1]] / med[ns[0]]
    log(f"  scaling: simulate(memory) {ns[0]} steps {med[ns[0]]:.3f} s, {ns[1]} steps {med[ns[1]]:.3f} s, "
        f"ratio {ratio:.2f} (target <= 12)")
    return {"n_small": ns[0], "n_large": ns[1], "times_small": times[ns[0]], "times_large": times[ns[1]],
            "median_small": med[ns[0]], "median_large": med[ns[1]], "ratio": ratio,
            "per_step_us_small": med[ns[0]] / ns[0] * 1e6, "per_step_us_large": med[ns[1]] / ns[1] * 1e6}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--quick", action="store_true", help="N up to 1e5, small caps (a couple of minutes)")
    g.add_argument("--smoke", action="store_true", help="N = 1e3 only (seconds; for the smoke test)")
    ap.add_argument("--problems", default="oscillator,train")
    ap.add_argument("--methods", default=",".join(LIB_METHODS + PYCAPUTO_METHODS))
    ap.add_argument("--out", default=None, help="results folder (default benchmarks/results)")
    args = ap.parse_args(argv)
    mode_name = "smoke" if args.smoke else ("quick" if args.quick else "full")
    mode = MODES[mode_name]
    methods = [m for m in args.methods.split(",") if m]
    if not pycaputo_available():
        log("pycaputo is not installed (pip install -e '.[bench]'): its rows are skipped")
        methods = [m for m in methods if not m.startswith("pycaputo")]
    t_start = time.perf_counter()
    info = machine_info()
    log(f"bench_solvers ({mode_name}): building exact references ...")
    problems = make_problems(load_exact())
    results = {"mode": mode_name, "machine": info, "T_end": T_END, "n_samples": N_SAMPLES,
               "problems": {}, "growth": GROWTH}
    for pname in args.problems.split(","):
        prob = problems[pname]
        entry = {"description": prob.description, "methods": {}}
        for method in methods:
            if method == "modal" and not prob.train.is_proportional:
                continue
            rows = measure(prob, method, mode)
            rows = extrapolate(rows, method, mode["ns"])
            entry["methods"][method] = {
                "rows": rows,
                "at_1e-6": time_to_error(rows, 1e-6),
            }
        results["problems"][pname] = entry
    results["scaling"] = scaling(mode)
    return finish("bench_solvers", "solvers", mode_name, results, args.out, t_start)


if __name__ == "__main__":
    sys.exit(main())
