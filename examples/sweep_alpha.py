"""Sweep the tooth material's fractional order α_1 = α_2 = α over [0, 1] on Dask: peak mesh force and
decay time of the start-up transient versus α.

The Table 1 train starts from rest, relaxed, with tau_in = 100 N·m stepped on at t = 0 and no load
(the train accelerates rigidly while the meshes ring). Each run's quasi-static mesh forces F_static,i
are those of the applied torques (`GearTrain.static_deflection`, the force each mesh carries once the
transient is gone, including the share that accelerates the rigid train).

Decay time t_d of the start-up transient: the earliest output time after which both mesh forces stay
within ±5 % of their quasi-static values up to t_end, i.e. t_d = t_{k+1} for the last output sample
t_k at which |F_mesh,i(t_k) − F_static,i| > 0.05·|F_static,i| for i = 1 or 2. When the last sample
itself is outside the band the transient has not decayed within t_end and t_d is NaN (plotted as a
cross at t_end). Lightly damped α (small α with Table 1's cα) rings longer than 20 ms.

    .venv/bin/python examples/sweep_alpha.py [--points 21] [--t-end 0.02] [--workers N | --scheduler ADDR]
                                             [--out out]

writes out/sweep_alpha.csv (one row per α: the `fracgear sweep` columns + decay_time) and
out/sweep_alpha.png.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from _common import pyplot, save_figure

import fracgear

BAND = 0.05   # 1: relative half-width of the settling band around the quasi-static force


def decay_time(train, result) -> dict:
    """{'decay_time': t_d [s]} as defined in the module docstring (computed on the worker)."""
    static = train.stiffnesses * train.static_deflection(result.torque[0])
    outside = np.nonzero((np.abs(result.force - static) > BAND * np.abs(static)).any(axis=1))[0]
    if len(outside) == 0:
        return {"decay_time": 0.0}
    k = outside[-1]
    return {"decay_time": float(result.time[k + 1]) if k + 1 < len(result.time) else float("nan")}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--points", type=int, default=21, help="number of α values in [0, 1] (default 21)")
    ap.add_argument("--t-end", type=float, default=0.02, help="simulated time per run [s] (default 0.02)")
    ap.add_argument("--step", type=float, default=1e-5, help="output step [s] (default 1e-5)")
    where = ap.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=None, help="local Dask worker processes (default: one per core)")
    where.add_argument("--scheduler", default=None, help="address of a running Dask scheduler")
    ap.add_argument("--out", type=Path, default=Path("out"), help="output folder (default out/)")
    args = ap.parse_args(argv)

    alphas = np.linspace(0.0, 1.0, args.points)
    args.out.mkdir(parents=True, exist_ok=True)
    csv = args.out / "sweep_alpha.csv"
    # "alpha_1,alpha_2": tied, both take each value (the CLI's --param alpha_1,alpha_2=0:1:21)
    table = fracgear.sweep({"alpha_1,alpha_2": alphas}, t_end=args.t_end, step=args.step, tau_in=100.0,
                           workers=args.workers, scheduler=args.scheduler, metrics=decay_time,
                           progress=True, out=csv)
    failed = table[table["error"] != ""]
    if len(failed):
        print(failed[["alpha_1", "error"]].to_string(index=False))
        return 1
    print(table[["alpha_1", "peak_F_mesh_1", "peak_F_mesh_2", "dynamic_factor_1", "decay_time"]]
          .to_string(index=False, float_format=lambda x: f"{x:.4g}"))
    png = plot(table, args.out / "sweep_alpha.png", args.t_end)
    print(f"wrote {csv} and {png}")
    return 0


def plot(table, path: Path, t_end: float) -> Path:
    """Peak mesh forces (with the quasi-static forces) and decay time versus α, one figure."""
    plt = pyplot()
    a = table["alpha_1"]
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(6.4, 6.4), sharex=True)
    for i, color in ((1, "C0"), (2, "C1")):
        top.plot(a, table[f"peak_F_mesh_{i}"], "o-", color=color, label=f"peak |F_mesh_{i}|")
        top.plot(a, table[f"F_static_{i}"], "--", color=color, label=f"quasi-static F_static_{i}")
    top.set_ylabel("mesh force [N]")
    top.legend(fontsize=8)
    top.grid(alpha=0.3)
    settled = table["decay_time"].notna()
    bottom.semilogy(a[settled], 1e3 * table["decay_time"][settled], "o-", color="C2",
                    label=f"decay time (±{BAND:.0%} band)")
    if (~settled).any():
        bottom.semilogy(a[~settled], np.full((~settled).sum(), 1e3 * t_end), "x", color="C3",
                        label=f"not decayed within t_end = {1e3 * t_end:g} ms")
    bottom.set_xlabel("fractional order α = α_1 = α_2 [1]")
    bottom.set_ylabel("decay time [ms]")
    bottom.legend(fontsize=8)
    bottom.grid(alpha=0.3, which="both")
    fig.suptitle("Table 1 train, tau_in = 100 N·m stepped on at t = 0")
    return save_figure(fig, path, dpi=110)


if __name__ == "__main__":
    raise SystemExit(main())
