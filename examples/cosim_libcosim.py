#!/usr/bin/env python3
"""The drive - gear - load system in libcosim (Open Simulation Platform) through libcosimpy.

    python examples/cosim_libcosim.py [--system dist/OspSystemStructure.xml | dist/DriveGearLoad.ssp]
                                      [--stop 0.1] [--out out] [--compare-fmpy]

Loads the system from the OSP system structure file (default) or the SSP archive, both written by
``build_fmu.py``; libcosim applies their initial values / ParameterBindings and steps the three
FMUs with its fixed-step (Jacobi) algorithm at the base step of the file (1e-5 s). A time-series
observer records the speeds, torques, angles, deflections and mesh forces at every step.
Writes ``<out>/cosim_libcosim.csv`` and ``<out>/cosim_libcosim.png`` and prints the speed ratio
after the start-up, the mesh forces against torque / base radius and the energy balance.
``--compare-fmpy`` also runs the SSP under ``fmpy.ssp.simulate_ssp`` and prints the largest
difference between the two importers at matching steps.

libcosim reports at step k the input value the gear held during step k, so the torque acting on
[t_k, t_k+1] is the *output* drive.tau / load.tau at t_k; the CSV has both.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402  (after the BLAS thread setting, which numpy reads when it loads)

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
from fracgear import GearTrain  # noqa: E402
from fracgear.solvers.base import OUTPUT_NAMES  # noqa: E402
from fracgear.tooling.system import COMPONENTS, STEP_SIZE, fmpy_parameter_set, plot_run, read_parameters  # noqa: E402

SIGNALS = ([("gear", n) for n in OUTPUT_NAMES] + [("gear", "tau_in"), ("gear", "tau_out"), ("drive", "omega"),
                                                  ("drive", "tau"), ("load", "omega"), ("load", "tau")])


def run_libcosim(system: Path, stop: float, step: float = STEP_SIZE):
    """Run the system file; returns (names, data) with one row per step including t = 0."""
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.ERROR)
    system = Path(system)
    step_ns = int(round(step * 1e9))
    if system.suffix == ".ssp":
        ex = CosimExecution.from_ssp_file(str(system), step_size=step_ns)
    else:
        ex = CosimExecution.from_osp_config_file(str(system))   # base step from the file
    idx = {c: ex.slave_index_from_instance_name(c) for c in COMPONENTS}
    vr = {(c, v.name.decode()): v.reference for c, i in idx.items() for v in ex.slave_variables(i)}
    n = int(round(stop / step))
    obs = CosimObserver.create_time_series(buffer_size=n + 2)
    ex.add_observer(obs)
    for c, name in SIGNALS:
        obs.start_time_series(idx[c], vr[c, name], CosimVariableType.REAL)
    if not ex.step(step_count=n):
        raise RuntimeError("libcosim execution failed")
    cols = []
    times = None
    for c, name in SIGNALS:
        # libcosimpy 0.0.6 drops one sample per step number 0 in the result: fetch 0..n-1 and n apart
        t0, s0, v0 = obs.time_series_real_samples(idx[c], vr[c, name], from_step=0, sample_count=n + 1)
        t1, s1, v1 = obs.time_series_real_samples(idx[c], vr[c, name], from_step=n, sample_count=1)
        steps = list(s0) + list(s1)
        if steps != list(range(n + 1)):
            raise RuntimeError(f"unexpected samples of {c}.{name}: steps {steps[:3]}...{steps[-3:]}")
        cols.append(np.array(list(v0) + list(v1)))
        times = np.array(list(t0) + list(t1)) * 1e-9
    return ["time"] + [f"{c}.{name}" for c, name in SIGNALS], np.column_stack([times, *cols])


def run_fmpy_ssp(ssp: Path, stop: float, step: float = STEP_SIZE):
    """The SSP under fmpy.ssp; rows relabelled to the end of their step (fmpy labels the start)."""
    from fmpy.ssp.simulation import simulate_ssp

    n = int(round(stop / step))
    r = simulate_ssp(str(ssp), stop_time=(n - 0.5) * step, step_size=step, parameter_set=fmpy_parameter_set(ssp))
    names = [x for x in r.dtype.names if x != "time"]
    data = np.column_stack([r["time"] + step] + [r[x] for x in names])
    return ["time"] + names, data


def summary(col: dict, train: GearTrain, t_settle: float) -> dict:
    t = col["time"]
    r = train.base_radii
    after = t >= t_settle
    ratio_err = float(np.max(np.abs(col["gear.omega_in"][after] / col["gear.omega_out"][after] / train.ratios[2] - 1)))
    # torque acting over [t_k, t_k+1] = output of the machine at t_k (Jacobi exchange)
    tau_in, tau_out = col["drive.tau"], col["load.tau"]
    w_drive = float(np.sum(tau_in[:-1] * np.diff(col["gear.theta_in"])))
    w_load = float(-np.sum(tau_out[:-1] * np.diff(col["gear.theta_out"])))
    J = np.array([train.J_1, train.J_2 + train.J_3, train.J_4])
    w = np.column_stack([col[f"gear.omega_{k}"] for k in ("in", "mid", "out")])
    d_kin = float(0.5 * J @ (w[-1] ** 2 - w[0] ** 2))
    F = np.column_stack([col["gear.F_mesh_1"], col["gear.F_mesh_2"]])
    d = np.column_stack([col["gear.delta_1"], col["gear.delta_2"]])
    e_mesh = float(np.sum(0.5 * (F[1:] + F[:-1]) * np.diff(d, axis=0)))
    return dict(ratio=train.ratios[2], ratio_err=ratio_err,
                F1_err=float(col["gear.F_mesh_1"][-1] / (tau_in[-1] / r[0]) - 1),
                F2_err=float(col["gear.F_mesh_2"][-1] / (-tau_out[-1] / r[3]) - 1),
                W_drive=w_drive, W_load=w_load, dE_kin=d_kin, E_mesh=e_mesh,
                residual=w_drive - w_load - d_kin - e_mesh)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--system", type=Path, default=ROOT / "dist" / "OspSystemStructure.xml",
                    help="OspSystemStructure.xml or .ssp (default dist/OspSystemStructure.xml)")
    ap.add_argument("--stop", type=float, default=0.1, help="stop time, s (default 0.1)")
    ap.add_argument("--settle", type=float, default=0.03, help="end of the start-up transient, s")
    ap.add_argument("--out", type=Path, default=ROOT / "out")
    ap.add_argument("--compare-fmpy", action="store_true", help="also run the SSP under fmpy.ssp and compare")
    ap.add_argument("--ssp", type=Path, default=None, help="SSP for --compare-fmpy (default: next to --system)")
    ap.add_argument("--no-plot", action="store_true")
    args = ap.parse_args(argv)
    if not args.system.exists():
        raise SystemExit(f"{args.system} not found: build it first (python build_fmu.py)")

    t0 = time.perf_counter()
    names, data = run_libcosim(args.system, args.stop)
    cpu = time.perf_counter() - t0
    args.out.mkdir(parents=True, exist_ok=True)
    csv_path, png_path = args.out / "cosim_libcosim.csv", args.out / "cosim_libcosim.png"
    np.savetxt(csv_path, data, delimiter=",", header=",".join(names), comments="", fmt="%.17g")
    col = {n: data[:, i] for i, n in enumerate(names)}
    params = read_parameters(args.system) if args.system.suffix == ".ssp" else {}
    train = GearTrain(**params.get("gear", {}))
    if not args.no_plot:
        plot_run(png_path, col, train, f"libcosim: {args.system.name}")
    s = summary(col, train, args.settle)
    print(f"libcosim ({args.system.name}): {len(data) - 1} steps to t = {data[-1, 0]:g} s in {cpu:.1f} s")
    print(f"final speeds: omega_in = {col['gear.omega_in'][-1]:.4f} rad/s, "
          f"omega_out = {col['gear.omega_out'][-1]:.4f} rad/s")
    print(f"speed ratio after t = {args.settle:g} s: max |omega_in/omega_out / {s['ratio']:.6f} - 1| = "
          f"{s['ratio_err']:.2e}")
    print(f"mesh forces at the end: F_mesh_1 / (tau_in/r_1) - 1 = {s['F1_err']:.2e}, "
          f"F_mesh_2 / (-tau_out/r_4) - 1 = {s['F2_err']:.2e}")
    print(f"energy: drive {s['W_drive']:.6g} J = load {s['W_load']:.6g} J + kinetic {s['dE_kin']:.6g} J "
          f"+ mesh {s['E_mesh']:.6g} J; residual {s['residual']:.2e} J")
    if args.compare_fmpy:
        ssp = args.ssp or args.system.with_name("DriveGearLoad.ssp")
        fnames, fdata = run_fmpy_ssp(ssp, args.stop)
        fcol = {n: fdata[:, i] for i, n in enumerate(fnames)}
        worst = 0.0
        for c, name in SIGNALS:
            key = f"{c}.{name}"
            if key not in fcol or name in ("tau_in", "tau_out", "omega"):
                continue   # inputs: the importers report them at different instants
            a, b = col[key][1:], fcol[key]
            worst = max(worst, float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300)))
        print(f"fmpy.ssp vs libcosim: largest difference at matching steps {worst:.2e} "
              "(relative to each signal's maximum)")
    print(f"wrote {csv_path}" + ("" if args.no_plot else f" and {png_path}"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
