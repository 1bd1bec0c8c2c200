#!/usr/bin/env python3
"""Nonlinear mesh (issue 13): cost per step of the ContactStepper against the linear mesh, side by side.

    python benchmarks/bench_mesh.py [--quick | --smoke] [--out DIR]

Table 1 at the default tolerance (1e-6), h = 1e-5 s, started at a steady speed (ω_in = 100 rad/s
along the rigid mode: mesh frequencies 812 Hz and 214 Hz) under a reversing balanced load
τ = T·sin(2π·f_load·t)·(1, 0, −i_total) with T = 100 N·m, f_load = 100 Hz (no rigid acceleration:
the speed stays steady; the flanks reverse 200 times a second). The same torques, step by step,
for every case (parameters of mesh 1; mesh 2 stays the linear mesh):

- linear mesh, `MemoryStepper` (what `make_stepper` gives for the seed's mesh);
- linear mesh, `ContactStepper` (the nonlinear-mesh solver on the linear mesh: its own overhead);
- backlash_1 = 20e-6 m (contacts open and close at each reversal);
- stiffness_ratio_1 = 1.5 (rectangular wave, contact ratio 1.7: two level changes per mesh cycle);
- backlash_1 = 20e-6 m and stiffness_ratio_1 = 1.5;
- ste_amplitude_1 = 1e-6 m (static transmission error, no events).

All steppers live in one process and run in rounds: each round gives every case one block of
steps (interleaved, so that a change in machine load hits all of them), the first block includes
the warm-up (first propagators). Every step is timed on its own (perf_counter), with the located
events (`stepper.events`) and the matrix exponentials it computed (scipy.linalg.expm is wrapped by
a counter here; the library is not changed). A do-nothing stepper in the same loop gives the cost
of the instrumentation. Reported per case: µs per step (block time / steps, median over the steady
rounds), the ratio to the linear mesh in the same round, events per 1000 steps, the cost of a step
with and without an event (steps without an expm), the warm-up (construction, first steps, expm
calls, the step of the last new expm), and each block's µs per step (flat over the history?).

Results: benchmarks/results/mesh.json (mesh_quick.json, mesh_smoke.json; or --out DIR) and a
Markdown table on stdout (docs/performance.md, "Nonlinear mesh").
"""
from __future__ import annotations

import argparse
import math
import statistics
import sys
import time

import _common  # noqa: F401  (sets BLAS threads)
from _common import finish, log, machine_info

import numpy as np
import scipy.linalg

from fracgear import GearTrain, make_stepper
from fracgear.contact import ContactStepper

H = 1e-5                    # s
OMEGA_IN = 100.0            # rad/s, initial (steady) input speed along the rigid mode
LOAD = 100.0                # N·m, amplitude of the reversing input torque
LOAD_FREQUENCY = 100.0      # Hz
CASES = {                   # name: (stepper, mesh parameters)
    "linear mesh, MemoryStepper": ("memory", {}),
    "linear mesh, ContactStepper": ("contact", {}),
    "backlash": ("memory", dict(backlash_1=20e-6)),
    "stiffness wave": ("memory", dict(stiffness_ratio_1=1.5)),
    "backlash + stiffness wave": ("memory", dict(backlash_1=20e-6, stiffness_ratio_1=1.5)),
    "STE": ("memory", dict(ste_amplitude_1=1e-6)),
}
LINEAR = "linear mesh, MemoryStepper"
SIZES = {"smoke": (4, 300, 2), "quick": (60, 200, 10), "full": (100, 1000, 10)}   # rounds, steps per block, blocks per window
WARM_STEPS = (1, 10, 100)
CONTACT_EVERY = 20          # steps between samples of contact_1 (outside the timed part)


class ExpmMeter:
    """scipy.linalg.expm with a count of the calls and their time (installed for this process)."""

    def __init__(self):
        self.calls, self.seconds, self._expm = 0, 0.0, scipy.linalg.expm

    def __call__(self, *args, **kwargs):
        t0 = time.perf_counter()
        out = self._expm(*args, **kwargs)
        self.seconds += time.perf_counter() - t0
        self.calls += 1
        return out


class NullStepper:
    """Does nothing: the cost of the timing loop itself."""

    events = 0

    def step(self, h, tau):
        pass

    def contact_state(self):
        return (1, 1)


def load(steps: int, train: GearTrain) -> np.ndarray:
    """(steps, 3) torques (N·m): the reversing balanced load, one row per step."""
    t = np.arange(steps) * H
    tau_in = LOAD * np.sin(2 * np.pi * LOAD_FREQUENCY * t)
    return np.stack([tau_in, np.zeros(steps), -tau_in * train.ratios[2]], axis=1)


def build(kind, params):
    """(stepper, construction seconds) at the steady speed."""
    train = GearTrain(**params)
    omega0 = OMEGA_IN * train.rigid_mode
    t0 = time.perf_counter()
    st = ContactStepper(train, omega0=omega0) if kind == "contact" else make_stepper(train, omega0=omega0)
    return st, time.perf_counter() - t0


class Run:
    """One case's stepper and its per-step records."""

    def __init__(self, name, stepper, setup_s, meter):
        self.name, self.st, self.setup_s, self.meter = name, stepper, setup_s, meter
        self.k = 0
        self.times, self.events, self.expms = [], [], []   # per step: s, events located, expm calls
        self.blocks = []                                    # per block: wall s, steps, expm s
        self.contacts = {}                                  # contact_1 value -> samples

    def block(self, tau, n):
        st, meter, perf = self.st, self.meter, time.perf_counter
        times, events, expms = self.times, self.events, self.expms
        ev, ex, expm_s = getattr(st, "events", 0), meter.calls, meter.seconds
        start = self.k
        t_block, cpu_block = perf(), time.thread_time()
        for k in range(start, start + n):
            row = tau[k]
            t0 = perf()
            st.step(H, row)
            t1 = perf()
            times.append(t1 - t0)
            e, x = st.events if hasattr(st, "events") else 0, meter.calls
            events.append(e - ev)
            expms.append(x - ex)
            ev, ex = e, x
            if k % CONTACT_EVERY == 0:
                c = int(st.contact_state()[0])
                self.contacts[c] = self.contacts.get(c, 0) + 1
        cpu, wall = time.thread_time() - cpu_block, perf() - t_block
        self.k += n
        self.blocks.append({"steps": n, "wall_s": wall, "cpu_s": cpu, "cpu_us_per_step": cpu / n * 1e6,
                            "events": int(sum(events[start:])), "expm_calls": int(sum(expms[start:])),
                            "expm_s": meter.seconds - expm_s})


def step_costs(run, skip):
    """Cost of steady steps (from step `skip` on, no expm) with and without a located event."""
    t = np.array(run.times[skip:]) * 1e6
    ev = np.array(run.events[skip:])
    ex = np.array(run.expms[skip:])
    quiet, eventful = (ex == 0) & (ev == 0), (ex == 0) & (ev > 0)
    out = {"steps_without_event": int(quiet.sum()), "steps_with_event": int(eventful.sum()),
           "steps_with_expm": int((ex > 0).sum())}
    if quiet.any():
        out["without_event_us"] = {"mean": float(t[quiet].mean()), "median": float(np.median(t[quiet]))}
    if eventful.any():
        out["with_event_us"] = {"mean": float(t[eventful].mean()), "median": float(np.median(t[eventful]))}
        out["events_per_event_step"] = float(ev[eventful].mean())
        if quiet.any():   # extra cost of one located event (the bisection), from the medians
            out["per_event_us"] = float((out["with_event_us"]["median"] - out["without_event_us"]["median"])
                                        / out["events_per_event_step"])
    return out


def windows(blocks, per_window, instrumentation_us):
    """Consecutive blocks merged into windows of `per_window` blocks: steps, µs/step (CPU), events, expm calls."""
    out = []
    for i in range(0, len(blocks), per_window):
        part = blocks[i:i + per_window]
        steps = sum(b["steps"] for b in part)
        out.append({"steps": steps, "us_per_step": sum(b["cpu_s"] for b in part) / steps * 1e6 - instrumentation_us,
                    "events": sum(b["events"] for b in part), "expm_calls": sum(b["expm_calls"] for b in part)})
    return out


def warmup(run, first_steps):
    """Construction, the first steps, expm calls in them and after the first window, the step of the last expm."""
    t, ex = np.array(run.times) * 1e6, np.array(run.expms)
    first = {str(n): {"us": float(t[:n].sum()), "expm_calls": int(ex[:n].sum())} for n in WARM_STEPS if n <= t.size}
    with_expm = np.flatnonzero(ex)
    return {"setup_ms": run.setup_s * 1e3, "first_steps": first,
            "last_expm_step": int(with_expm[-1]) + 1 if with_expm.size else 0,
            "expm_calls": int(ex.sum()), "expm_calls_after_first_window": int(ex[first_steps:].sum()),
            "expm_s": float(sum(b["expm_s"] for b in run.blocks))}


def flatness(wins, linear_wins):
    """Windows 2.. (steady): spread of µs/step and of the ratio to the linear mesh, and the trend of the ratio
    over the run (least-squares line: its change from the first to the last steady window, relative)."""
    us = np.array([w["us_per_step"] for w in wins[1:]])
    ratio = us / np.array([w["us_per_step"] for w in linear_wins[1:]])
    out = {"max_over_min": float(us.max() / us.min()), "ratio_max_over_min": float(ratio.max() / ratio.min())}
    if ratio.size > 1:
        slope = np.polyfit(np.arange(ratio.size), ratio, 1)[0]
        out["ratio_trend_over_run"] = float(slope * (ratio.size - 1) / ratio.mean())
    return out


def summarise(runs, instrumentation_us, per_window):
    """Per case. A block's µs/step is its CPU time per step less the instrumentation's; the steady part
    is everything after the first window (which holds the warm-up). µs/step and × linear: medians over
    the steady windows (each holds whole load periods, so its events and expm calls are a fair share;
    a median over short blocks would hide them)."""
    for run in runs.values():
        for b in run.blocks:
            b["us_per_step"] = b["cpu_us_per_step"] - instrumentation_us
    linear = runs[LINEAR]
    linear_wins = windows(linear.blocks, per_window, instrumentation_us)
    out = {}
    for name, run in runs.items():
        if name == "instrumentation":
            continue
        steady = run.blocks[per_window:]
        wins = [{**w, "ratio_to_linear": w["us_per_step"] / lw["us_per_step"]}
                for w, lw in zip(windows(run.blocks, per_window, instrumentation_us), linear_wins)]
        st = run.st
        out[name] = {
            "parameters": CASES[name][1], "stepper": type(st).__name__,
            "us_per_step": statistics.median(w["us_per_step"] for w in wins[1:]),
            "ratio_to_linear": statistics.median(w["ratio_to_linear"] for w in wins[1:]),
            "first_window_us_per_step": wins[0]["us_per_step"],
            "events_per_1000_steps": 1000.0 * sum(b["events"] for b in steady) / sum(b["steps"] for b in steady),
            "step_costs": step_costs(run, wins[0]["steps"]),
            "warmup": warmup(run, wins[0]["steps"]),
            "flatness": flatness(wins, linear_wins),
            "windows": wins,
            "contact_1_samples": {str(k): v for k, v in sorted(run.contacts.items())},
            "cached_propagators": len(getattr(st, "_maps", getattr(st, "_expm_cache", {}))),
            "cache_size": getattr(type(st), "_CACHE_SIZE", None),
            "blocks": run.blocks,
        }
    return out


def markdown(summary, instrumentation_us, rounds, steps_per_block, per_window):
    """Three tables: the steady cost per step, the warm-up, µs/step per window over the run."""
    window = steps_per_block * per_window
    lines = [f"h = {H:g} s; {rounds} rounds of {steps_per_block} steps per case, interleaved; windows of {window} "
             f"steps; µs/step = CPU time (thread) per step of a window, less the instrumentation "
             f"({instrumentation_us:.2f} µs), median over the windows after the first; × linear = median of the "
             "windows' ratios; step costs: "
             "medians of the single steps (wall clock) without an expm, after the first window.", "",
             "| case | µs/step | × linear | events / 1000 steps | step without event (µs) | step with event (µs) "
             "| per event (µs) | steady windows: µs/step max/min, × linear max/min | trend of × linear over the run |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for name, s in summary.items():
        c, f = s["step_costs"], s["flatness"]
        med = {k: f"{c[k]['median']:.1f}" if k in c else "–" for k in ("without_event_us", "with_event_us")}
        lines.append("| " + " | ".join([
            name, f"{s['us_per_step']:.1f}", f"{s['ratio_to_linear']:.2f}", f"{s['events_per_1000_steps']:.1f}",
            med["without_event_us"], med["with_event_us"], f"{c['per_event_us']:.0f}" if "per_event_us" in c else "–",
            f"{f['max_over_min']:.2f}, {f['ratio_max_over_min']:.2f}",
            f"{f['ratio_trend_over_run']:+.1%}" if "ratio_trend_over_run" in f else "–"]) + " |")
    lines += ["", f"| case | set-up (ms) | first step (ms) | first 100 steps (ms) | first window µs/step | expm calls "
              "(after the first window) | time in expm (ms) | last expm at step | propagators cached / cache size |",
              "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for name, s in summary.items():
        w = s["warmup"]
        first = w["first_steps"]
        lines.append("| " + " | ".join([
            name, f"{w['setup_ms']:.1f}", f"{first['1']['us'] / 1e3:.1f}",
            f"{first['100']['us'] / 1e3:.1f}" if "100" in first else "–", f"{s['first_window_us_per_step']:.1f}",
            f"{w['expm_calls']} ({w['expm_calls_after_first_window']})", f"{w['expm_s'] * 1e3:.0f}",
            f"{w['last_expm_step']}", f"{s['cached_propagators']} / {s['cache_size']}"]) + " |")
    count = len(next(iter(summary.values()))["windows"])
    lines += ["", "| µs/step in window (of " + f"{window} steps) | " + " | ".join(str(i + 1) for i in range(count)) + " |",
              "|---|" + "---:|" * count]
    for name, s in summary.items():
        lines.append(f"| {name} | " + " | ".join(f"{w['us_per_step']:.1f}" for w in s["windows"]) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--quick", action="store_true")
    g.add_argument("--smoke", action="store_true")
    ap.add_argument("--out", default=None, help="results folder (default benchmarks/results)")
    args = ap.parse_args(argv)
    mode = "smoke" if args.smoke else ("quick" if args.quick else "full")
    rounds, n, per_window = SIZES[mode]
    t_start = time.perf_counter()
    results = {"mode": mode, "machine": machine_info(), "h": H, "omega_in": OMEGA_IN, "load_N_m": LOAD,
               "load_frequency_Hz": LOAD_FREQUENCY, "rounds": rounds, "steps_per_block": n,
               "blocks_per_window": per_window}
    log(f"bench_mesh ({mode}): {len(CASES)} cases, {rounds} rounds of {n} steps, interleaved ...")
    meter = ExpmMeter()
    scipy.linalg.expm = meter          # the library calls scipy.linalg.expm through the module
    tau = load(rounds * n, GearTrain())
    runs = {"instrumentation": Run("instrumentation", NullStepper(), 0.0, meter)}
    for name, (kind, params) in CASES.items():
        runs[name] = Run(name, *build(kind, params), meter)
    for r in range(rounds):
        for run in runs.values():
            run.block(tau, n)
        if (r + 1) % per_window == 0:
            log(f"  round {r + 1}/{rounds}: " + ", ".join(f"{k} {v.blocks[-1]['cpu_us_per_step']:.1f}"
                                                          for k, v in runs.items()) + " µs/step (CPU)")
    inst = statistics.median(b["cpu_us_per_step"] for b in runs["instrumentation"].blocks)
    results["instrumentation_us_per_step"] = inst
    results["cases"] = summarise(runs, inst, per_window)
    results["table"] = markdown(results["cases"], inst, rounds, n, per_window)
    log(results["table"])
    return finish("bench_mesh", "mesh", mode, results, args.out, t_start)


if __name__ == "__main__":
    sys.exit(main())
