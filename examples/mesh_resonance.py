"""Ramp the input speed through the first mesh resonances: dynamic factor of mesh 1 against mesh frequency,
with and without backlash, for two fractional orders α.

The Table 1 train gets a rectangular mesh-stiffness wave on stage 1 (`stiffness_ratio_1`, default 1.5,
contact ratio 1.7) and optionally a static transmission error (`--ste`, amplitude of its first harmonic);
stage 2 keeps its constant linear mesh. The elastic natural frequencies are 5.63 kHz (mostly straining
mesh 2) and 10.51 kHz (mostly straining mesh 1, `GearTrain.natural_frequencies`). The mesh frequency of
stage 1 is f_1 = z_1·ω_in/(2π) (the output `mesh_frequency_1`).

Drive and load: a stiff speed controller on tau_in holds the pinion on a speed ramp ω_ref(t),
    tau_in = load + J_1·ω_ref' + K·(ω_ref − ω_in),   K = J_r·BANDWIDTH,
and the output (a dynamometer) carries the resisting torque of the load less the torque that the ramp
of everything behind mesh 1 needs,
    tau_out = −i·(load − (J_r − J_1)·ω_ref'),
(i = 5.4241 the train ratio, J_r the train's inertia reduced to the pinion; then u0ᵀτ = J_r·ω_ref' +
K·(ω_ref − ω_in)), so that the static force of mesh 1 stays load/r_1 on the way up and down alike and
the dynamic factors of the two ramps refer to the same load. The controller's bandwidth
(BANDWIDTH = 300 rad/s) is far below the natural frequencies: its damping of the elastic modes is
0.13 % (mode 1) and 0.24 % (mode 2) of critical.

Each run starts in the quasi-static state at its first speed, holds that speed for `--hold` and then ramps
f_1 linearly between `--f-low` and `--f-high` in `--ramp` seconds; with backlash both directions are run
(the jump of a softening resonance depends on the direction), without backlash (the linear, time-varying
mesh: no jumps) only the way up. The fractional coefficient is scaled with α as in the paper's figures
(`fracgear.tooling.paper.figure_train`, "matched": κ·ω_1^α = 0.136 for every α). The memory solver
(`fracgear.make_stepper`) advances the train in steps of `--step` (2 µs: at least 38 per mesh cycle, so
that the solver needs no internal steps for the stiffness wave) with the torques held over each step; the
mesh events (contact lost and regained, stiffness level changes) are located by the solver's root finder
to `--event-tolerance` (default the solver's, 1e-15 s: round-off; a looser value changes the results only
by rounding and saves nothing).

Reported per mesh cycle of stage 1 (from one roll of the pinion by 2π/z_1 to the next): the peak of
`dynamic_factor_1` (F_mesh_1 / F_static_1), its least value, the share of the cycle in which mesh 1 did
not transmit (contact_1 ≠ 1) and the mean mesh frequency. Printed per run: the largest peak, the least
dynamic factor, the mesh events; per α the bands where the ramps up and down differ (`hysteresis`).

    .venv/bin/python examples/mesh_resonance.py [--alphas 0.3 0.6] [--backlash 20e-6] [--ramp 0.3]
                                                [--quick] [--out out]

writes out/mesh_resonance.csv (one row per mesh cycle and run) and out/mesh_resonance.png.
"""
from __future__ import annotations

import argparse
import csv
import math
import time
from pathlib import Path

import numpy as np
from _common import pyplot, save_figure

import fracgear
from fracgear.solvers.settings import EVENT_TOLERANCE
from fracgear.tooling.paper import figure_train, modal_coefficients

BANDWIDTH = 300.0     # rad/s: speed controller gain K over the reduced inertia J_r
SMOOTHING = 9         # mesh cycles: running median of the peaks before up and down ramps are compared
HYSTERESIS = 0.2      # 1: relative difference of the two ramps' peaks that counts as two coexisting responses
MIN_BAND = 50.0       # Hz: narrowest band of coexisting responses reported
GRID = 5.0            # Hz: frequency grid on which the ramps are compared


def ramp_train(alpha: float, backlash: float, stiffness_ratio: float, ste: float) -> fracgear.GearTrain:
    """The Table 1 train with stage 1's stiffness wave, transmission error and backlash at order α."""
    base = fracgear.GearTrain(stiffness_ratio_1=stiffness_ratio, ste_amplitude_1=ste, backlash_1=backlash)
    return figure_train(base, alpha)


def run(train, f_from: float, f_to: float, *, ramp: float, hold: float, load: float, step: float,
        event_tolerance: float, progress=None) -> dict:
    """Ramp the mesh frequency of stage 1 from f_from to f_to (Hz) in `ramp` s after `hold` s at f_from.

    Returns per step: time (s), pinion angle (rad), mesh frequency 1 (Hz), dynamic factor 1 (1) and
    contact state 1, and the number of mesh events the solver located.
    """
    z1 = train.z_1
    u0 = train.rigid_mode
    J1, Jr, ratio = train.J_1, float(u0 @ train.mass_matrix @ u0), train.ratios[2]
    gain = Jr * BANDWIDTH
    w_from, w_to = (2 * math.pi * f / z1 for f in (f_from, f_to))
    accel = (w_to - w_from) / ramp                      # rad/s², pinion, during the ramp
    n = round((hold + ramp) / step)
    stepper = fracgear.make_stepper(train, omega0=w_from * u0, quasi_static_tau=(load, 0.0, -ratio * load),
                                    event_tolerance=event_tolerance)
    out = {k: np.empty(n) for k in ("time", "theta_in", "mesh_frequency_1", "dynamic_factor_1", "contact_1")}
    tau = np.zeros(3)
    for k in range(n):
        t = k * step
        ramping = t >= hold
        w_ref = w_from + accel * max(0.0, t - hold)
        a_ref = accel if ramping else 0.0
        tau[0] = load + J1 * a_ref + gain * (w_ref - stepper.outputs[3])
        tau[2] = -ratio * (load - (Jr - J1) * a_ref)
        stepper.step(step, tau)
        contact, _, f1, _, df1, _ = stepper.mesh_outputs()
        out["time"][k], out["theta_in"][k] = stepper.time, stepper.outputs[0]
        out["mesh_frequency_1"][k], out["dynamic_factor_1"][k], out["contact_1"][k] = f1, df1, contact
        if progress is not None:
            progress.update()
    out["events"] = stepper.events
    out["ramping"] = out["time"] > hold
    return out


def cycle_peaks(result: dict, teeth: int) -> dict:
    """Per mesh cycle of stage 1 during the ramp: mean mesh frequency (Hz), peak and least dynamic
    factor (1), and the share of the cycle's samples in which mesh 1 did not transmit (contact_1 ≠ 1)."""
    keep = result["ramping"]
    cycle = np.floor(teeth * result["theta_in"][keep] / (2 * math.pi)).astype(np.int64)
    starts = np.flatnonzero(np.r_[True, np.diff(cycle) != 0])
    counts = np.diff(np.r_[starts, cycle.size])
    whole = slice(1, len(starts) - 1)                   # the first and the last cycle are cut by the ramp
    f, df = result["mesh_frequency_1"][keep], result["dynamic_factor_1"][keep]
    apart = (result["contact_1"][keep] != 1).astype(float)
    return {"mesh_frequency_1": (np.add.reduceat(f, starts) / counts)[whole],
            "peak_dynamic_factor_1": np.maximum.reduceat(df, starts)[whole],
            "least_dynamic_factor_1": np.minimum.reduceat(df, starts)[whole],
            "share_not_transmitting": (np.add.reduceat(apart, starts) / counts)[whole]}


def smoothed(peaks: dict, grid: np.ndarray) -> np.ndarray:
    """The peak dynamic factor per cycle as a running median over SMOOTHING cycles (which removes the
    cycle-to-cycle scatter of non-periodic motion), interpolated onto the mesh frequencies `grid` (Hz)."""
    f, p = peaks["mesh_frequency_1"], peaks["peak_dynamic_factor_1"]
    order = np.argsort(f)
    f, p = f[order], p[order]
    med = np.median(np.lib.stride_tricks.sliding_window_view(p, SMOOTHING), axis=1)
    return np.interp(grid, f[SMOOTHING // 2: SMOOTHING // 2 + med.size], med, left=np.nan, right=np.nan)


def hysteresis(up: dict, down: dict) -> list[tuple[float, float]]:
    """Bands (f_low, f_high) (Hz), at least MIN_BAND wide, in which the smoothed peaks of the ramp up
    and the ramp down differ by more than HYSTERESIS of the larger one: where two responses coexist,
    bounded by the jumps (down at f_low on the way down, up at f_high on the way up)."""
    lo = max(up["mesh_frequency_1"].min(), down["mesh_frequency_1"].min())
    hi = min(up["mesh_frequency_1"].max(), down["mesh_frequency_1"].max())
    grid = np.arange(lo, hi, GRID)
    a, b = smoothed(up, grid), smoothed(down, grid)
    apart = np.abs(a - b) > HYSTERESIS * np.fmax(a, b)
    edges = np.flatnonzero(np.diff(np.r_[False, apart, False].astype(int)))
    return [(grid[i], grid[j - 1]) for i, j in zip(edges[::2], edges[1::2], strict=True)
            if grid[j - 1] - grid[i] >= MIN_BAND]


def resonances(train) -> list[tuple[str, float]]:
    """(label, Hz) of the mesh resonances the stiffness wave can excite: the peaks of the modal receptance
    1/|−ω² + a(iω)^α + b| of both elastic modes (the fractional element stiffens them) and the
    superharmonics f/2, f/3 of mode 2, which the harmonics of the rectangular wave excite."""
    from scipy.optimize import minimize_scalar

    alpha = train.alpha_1
    out = []
    for s in (1, 2):
        a, b = modal_coefficients(train, s)
        w0 = math.sqrt(b)
        res = minimize_scalar(lambda w, a=a, b=b: abs(-w * w + a * (1j * w) ** alpha + b), bounds=(0.5 * w0, 2 * w0),
                              method="bounded", options={"xatol": 1e-3})
        out.append((f"f_{s}", res.x / (2 * math.pi)))
    f2 = out[1][1]
    return out + [("f_2/2", f2 / 2), ("f_2/3", f2 / 3)]


def cases(alphas, backlash: float) -> list[tuple[float, float, str]]:
    """(α, backlash, direction) of every run: with backlash up and down, without only up."""
    out = []
    for a in alphas:
        out += [(a, 0.0, "up"), (a, backlash, "up"), (a, backlash, "down")]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--alphas", type=float, nargs="+", default=[0.3, 0.6], help="fractional orders (default 0.3 0.6)")
    ap.add_argument("--backlash", type=float, default=20e-6, help="backlash_1 [m] (default 20e-6)")
    ap.add_argument("--stiffness-ratio", type=float, default=1.5, help="stiffness_ratio_1 [1] (default 1.5)")
    ap.add_argument("--ste", type=float, default=0.0, help="ste_amplitude_1 [m] (default 0)")
    ap.add_argument("--load", type=float, default=50.0, help="load torque at the pinion [N·m] (default 50)")
    ap.add_argument("--f-low", type=float, default=3500.0, help="lowest mesh frequency of stage 1 [Hz] (default 3500)")
    ap.add_argument("--f-high", type=float, default=13000.0,
                    help="highest mesh frequency of stage 1 [Hz] (default 13000)")
    ap.add_argument("--ramp", type=float, default=0.3, help="duration of each ramp [s] (default 0.3)")
    ap.add_argument("--hold", type=float, default=0.02,
                    help="time at the first speed before the ramp [s] (default 0.02)")
    ap.add_argument("--step", type=float, default=2e-6, help="communication step [s] (default 2e-6)")
    ap.add_argument("--event-tolerance", type=float, default=EVENT_TOLERANCE.default,
                    help=f"event_tolerance of the memory solver [s] (default {EVENT_TOLERANCE.default:g})")
    ap.add_argument("--quick", action="store_true", help="short ramps over 9-12 kHz, one α (for the tests)")
    ap.add_argument("--out", type=Path, default=Path("out"), help="output folder (default out/)")
    args = ap.parse_args(argv)
    if args.quick:
        args.alphas, args.f_low, args.f_high, args.ramp, args.hold = args.alphas[:1], 9000.0, 12000.0, 0.01, 0.002

    from tqdm import tqdm

    runs = cases(args.alphas, args.backlash)
    per_run = round((args.hold + args.ramp) / args.step)
    args.out.mkdir(parents=True, exist_ok=True)
    rows, peaks_of, summary = [], {}, []
    start = time.perf_counter()
    with tqdm(total=per_run * len(runs), unit="step", unit_scale=True, desc="mesh resonance") as bar:
        for alpha, backlash, direction in runs:
            train = ramp_train(alpha, backlash, args.stiffness_ratio, args.ste)
            span = (args.f_low, args.f_high) if direction == "up" else (args.f_high, args.f_low)
            result = run(train, *span, ramp=args.ramp, hold=args.hold, load=args.load, step=args.step,
                         event_tolerance=args.event_tolerance, progress=bar)
            peaks = peaks_of[alpha, backlash, direction] = cycle_peaks(result, train.z_1)
            k = int(np.argmax(peaks["peak_dynamic_factor_1"]))
            summary.append(f"{alpha:5.2f} {1e6 * backlash:8.1f} {direction:>4} "
                           f"{peaks['peak_dynamic_factor_1'][k]:8.3f} "
                           f"{peaks['mesh_frequency_1'][k]:8.0f} {peaks['least_dynamic_factor_1'].min():8.3f} "
                           f"{peaks['share_not_transmitting'].max():8.3f} {result['events']:7d}")
            for j in range(peaks["mesh_frequency_1"].size):
                rows.append([alpha, backlash, direction] + [float(v[j]) for v in peaks.values()])
    elapsed = time.perf_counter() - start

    path = args.out / "mesh_resonance.csv"
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["alpha", "backlash_1", "direction", *peaks.keys()])
        w.writerows(rows)
    print(f"{'alpha':>5} {'b [µm]':>8} {'ramp':>4} {'peak DF':>8} {'at [Hz]':>8} {'least DF':>8} "
          f"{'apart':>8} {'events':>7}   (apart: largest share of a cycle without transmission)")
    print("\n".join(summary))
    bands = {}
    for alpha in args.alphas:
        bands[alpha] = hysteresis(peaks_of[alpha, args.backlash, "up"], peaks_of[alpha, args.backlash, "down"])
        text = ", ".join(f"{lo:.0f}-{hi:.0f} Hz" for lo, hi in bands[alpha]) or "none"
        print(f"alpha = {alpha:g}: ramps up and down differ by > {HYSTERESIS:.0%} in {text}")
    png = plot(peaks_of, bands, args, args.out / "mesh_resonance.png")
    print(f"{len(runs)} runs of {per_run} steps in {elapsed:.1f} s; wrote {path} and {png}")
    return 0


def plot(peaks_of: dict, bands: dict, args, path: Path) -> Path:
    """Peak dynamic factor per mesh cycle against mesh frequency, one panel per α, with the linear
    resonances and the bands where the two ramps differ."""
    plt = pyplot()
    fig, axes = plt.subplots(len(args.alphas), 1, figsize=(7.2, 3.0 * len(args.alphas) + 0.6), sharex=True,
                             squeeze=False)
    styles = {(False, "up"): dict(color="0.55", lw=1.6, label="no backlash (two-sided linear mesh)"),
              (True, "up"): dict(color="C3", lw=0.8, label=f"backlash {1e6 * args.backlash:g} µm, speed up"),
              (True, "down"): dict(color="C0", lw=0.8, label=f"backlash {1e6 * args.backlash:g} µm, speed down")}
    for ax, alpha in zip(axes[:, 0], args.alphas, strict=True):
        for (slack, direction), style in styles.items():
            peaks = peaks_of[alpha, args.backlash if slack else 0.0, direction]
            ax.plot(peaks["mesh_frequency_1"] / 1e3, peaks["peak_dynamic_factor_1"], **style)
        for lo, hi in bands[alpha]:
            ax.axvspan(lo / 1e3, hi / 1e3, color="C1", alpha=0.12, lw=0)
        for label, f in resonances(ramp_train(alpha, 0.0, args.stiffness_ratio, args.ste)):
            if args.f_low <= f <= args.f_high:
                ax.axvline(f / 1e3, color="k", lw=0.6, ls="--")
                top = label == "f_1"            # f_1 lies next to f_2/2: its label goes to the top
                ax.annotate(label, (f / 1e3, 1.0 if top else 0.0), xycoords=("data", "axes fraction"),
                            xytext=(2, -10 if top else 3), textcoords="offset points", fontsize=7)
        ax.set_ylabel("peak F_mesh_1 / F_static_1 [1]")
        ax.set_title(f"α = {alpha:g}", fontsize=9, loc="left")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7, loc="upper center")
    axes[-1, 0].set_xlabel("mesh frequency of stage 1, z_1·ω_in/2π [kHz]")
    ste = f", ste_amplitude_1 = {1e6 * args.ste:g} µm" if args.ste else ""
    fig.suptitle(f"Table 1 train, stiffness_ratio_1 = {args.stiffness_ratio:g}{ste}, load {args.load:g} N·m, "
                 f"ramps of {args.ramp:g} s\ndashed: linear mesh resonances; shaded: the two ramps differ "
                 f"by > {HYSTERESIS:.0%}", fontsize=8)
    return save_figure(fig, path, dpi=120)


if __name__ == "__main__":
    raise SystemExit(main())
