#!/usr/bin/env python3
"""Demo: run GearTransmission.fmu's default experiment with `fmpy simulate` and a torque input file.

    python examples/demo.py [--fmu dist/GearTransmission.fmu] [--input examples/demo_input.csv]
                            [--out out] [--start-values NAME VALUE ...]

The input file (examples/demo_input.csv) steps the Table 1 pinion torque (100 N.m) on at
t = 1 ms against the Table 1 output load (-258.4 N.m, resisting). The two torques do not balance
(a balancing load would be about -542 N.m), so the train accelerates while the meshes ring out.
The script calls the `fmpy simulate` command line, prints a short summary (speeds, mesh forces,
final deflections against the quasi-static ones) and writes out/demo.png (angles, speeds, mesh
forces) and out/demo_result.csv.
"""
from __future__ import annotations

import argparse
import csv
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
RPM = 60.0 / (2.0 * math.pi)
OUTPUTS = ("theta_in", "theta_mid", "theta_out", "omega_in", "omega_mid", "omega_out",
           "delta_1", "delta_2", "F_mesh_1", "F_mesh_2")


NEXT_STEPS = """
Try next (first `. .venv/bin/activate`, or write .venv/bin/fmpy, .venv/bin/python, .venv/bin/fracgear):
  fmpy simulate dist/GearTransmission.fmu --input-file examples/demo_input.csv \\
      --start-values J_4 0.02 alpha_2 0.3 --output-file out/result.csv
  fmpy simulate dist/GearTransmission_fmi3.fmu --start-values solver reference --show-plot
  fmpy simulate dist/GearTransmissionNative.fmu --stop-time 1 --output-interval 1e-5 \\
      --output-file out/native.csv        # the native C FMU (no Python needed by the importer)
  fmpy simulate dist/GearTransmission.fmu --input-file examples/demo_input.csv \\
      --start-values backlash_1 20e-6 stiffness_ratio_1 1.5 --output-file out/backlash.csv
                                          # 20 um backlash and a stiffness wave: contact_1, dynamic_factor_1
  python examples/mesh_resonance.py --quick   # run-up through the mesh resonances, out/mesh_resonance.png
  examples/gear_alone.sh                  # load impact on the output shaft, out/gear_alone.csv
  python examples/cosim_master.py         # drive - gear - load, scripted master, out/cosim_master.png
  python examples/cosim_libcosim.py       # the same system in libcosim, out/cosim_libcosim.png
  fracgear modes                          # natural frequencies and mode shapes
  fracgear figures --out out/figures      # the paper's Figures 2-7
  fracgear sweep --param alpha_1,alpha_2=0:1:11 --t-end 1e-2 --plot --out out/sweep.csv
                                          # a parameter study on Dask (docs/sweep.md)
  make test                               # the test suite"""


def run_fmpy(fmu: Path, input_file: Path, result: Path, start_values: list[str]) -> None:
    args = ["simulate", str(fmu), "--input-file", str(input_file),
            "--output-file", str(result), "--output-variables", *OUTPUTS]
    if start_values:
        args += ["--start-values", *start_values]
    print("$ fmpy " + " ".join(args))
    subprocess.run([fmpy_command(), *args], check=True, env=single_threaded_blas())


def fmpy_command() -> str:
    """The `fmpy` command of the Python running this script (.venv/bin/fmpy), else the one on PATH."""
    here = Path(sys.executable).with_name("fmpy")
    return str(here) if here.exists() else "fmpy"


def single_threaded_blas() -> dict:
    """Environment for the simulation process: BLAS on one thread unless the user chose otherwise.

    The solver works with ~150x150 matrices; multi-threaded BLAS only adds overhead there (a
    matrix exponential per new step size takes ~15 ms on one thread and can take ~0.3 s with
    threads competing on a busy machine).
    """
    env = dict(os.environ)
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        env.setdefault(var, "1")
    return env


def read_csv(path: Path) -> dict[str, np.ndarray]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    names = [n.strip().strip('"') for n in rows[0]]
    data = np.array([[float(x) for x in r] for r in rows[1:] if r])
    return {n: data[:, i] for i, n in enumerate(names)}


def quasi_static(input_file: Path, start_values: list[str]):
    """Quasi-static mesh deflections and forces for the final torques (library, for comparison)."""
    from fracgear import GearTrain
    from fracgear.model.train import PARAMETER_BY_NAME

    params = {}
    for name, value in zip(start_values[::2], start_values[1::2], strict=False):
        if name in PARAMETER_BY_NAME:
            params[name] = PARAMETER_BY_NAME[name].check(value)   # a number, a teeth count or a Boolean
    train = GearTrain(**params)
    inp = read_csv(input_file)
    tau = np.array([inp.get(k, np.zeros(1))[-1] for k in ("tau_in", "tau_mid", "tau_out")])
    delta = train.static_deflection(tau)
    return train, tau, delta, train.stiffnesses * delta


def summary(res: dict[str, np.ndarray], train, tau, delta_qs, force_qs) -> str:
    t = res["time"]
    i12, i34, i = train.ratios
    last = {k: v[-1] for k, v in res.items()}
    lines = [
        f"GearTransmission demo: t = 0 .. {t[-1]:g} s, {len(t) - 1} communication steps",
        f"final torques: tau_in = {tau[0]:g} N.m, tau_mid = {tau[1]:g} N.m, tau_out = {tau[2]:g} N.m "
        f"(balancing load: {-tau[0] * i:.1f} N.m)",
        "final speeds: " + ", ".join(f"{k} = {last[k] * RPM:.1f} rpm" for k in ("omega_in", "omega_mid", "omega_out"))
        + f"; omega_in/omega_out = {last['omega_in'] / last['omega_out']:.4f} (ratio {i:.4f})"
        if last["omega_out"] != 0 else "final speeds: 0",
    ]
    for k in (1, 2):
        f = res[f"F_mesh_{k}"]
        lines.append(f"mesh {k}: F_mesh_{k} max {f.max() / 1e3:.3f} kN, min {f.min() / 1e3:.3f} kN, "
                     f"final {f[-1] / 1e3:.3f} kN (quasi-static {force_qs[k - 1] / 1e3:.3f} kN)")
    for k in (1, 2):
        lines.append(f"final deflection delta_{k} = {last[f'delta_{k}'] * 1e6:.4f} um "
                     f"(quasi-static {delta_qs[k - 1] * 1e6:.4f} um)")
    return "\n".join(lines)


def plot(res: dict[str, np.ndarray], png: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t_ms = res["time"] * 1e3
    fig, ax = plt.subplots(3, 1, figsize=(8, 9), sharex=True)
    for k, label in (("theta_in", "pinion"), ("theta_mid", "intermediate"), ("theta_out", "output")):
        ax[0].plot(t_ms, res[k], label=label)
    ax[0].set_ylabel("angle (rad)")
    for k, label in (("omega_in", "pinion"), ("omega_mid", "intermediate"), ("omega_out", "output")):
        ax[1].plot(t_ms, res[k] * RPM, label=label)
    ax[1].set_ylabel("speed (rpm)")
    for k, label in (("F_mesh_1", "stage 1"), ("F_mesh_2", "stage 2")):
        ax[2].plot(t_ms, res[k] / 1e3, label=label)
    ax[2].set_ylabel("tooth force (kN)")
    ax[2].set_xlabel("time (ms)")
    for a in ax:
        a.grid(True, alpha=0.3)
        a.legend(loc="upper left")
    fig.suptitle("GearTransmission.fmu: Table 1 pinion torque stepped on against the output load")
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--fmu", type=Path, default=ROOT / "dist" / "GearTransmission.fmu")
    ap.add_argument("--input", type=Path, default=HERE / "demo_input.csv")
    ap.add_argument("--out", type=Path, default=ROOT / "out", help="folder for demo.png and demo_result.csv")
    ap.add_argument("--start-values", nargs="*", default=[], metavar="NAME VALUE",
                    help="start values passed to fmpy simulate (pairs)")
    args = ap.parse_args(argv)
    if len(args.start_values) % 2:
        ap.error("--start-values takes NAME VALUE pairs")
    if not args.fmu.exists():
        ap.error(f"{args.fmu} not found: build it with `make fmus` (or python build_fmu.py)")
    args.out.mkdir(parents=True, exist_ok=True)
    result = args.out / "demo_result.csv"
    run_fmpy(args.fmu, args.input, result, args.start_values)
    res = read_csv(result)
    missing = [k for k in OUTPUTS if k not in res]
    if missing:
        raise SystemExit(f"result lacks {missing}")
    train, tau, delta_qs, force_qs = quasi_static(args.input, args.start_values)
    print(summary(res, train, tau, delta_qs, force_qs))
    png = args.out / "demo.png"
    plot(res, png)
    print(f"wrote {result} and {png}")
    print(NEXT_STEPS)
    return 0


if __name__ == "__main__":
    sys.exit(main())
