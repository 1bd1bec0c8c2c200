#!/usr/bin/env python3
"""Cost of the GearTransmission FMU per communication step, and 1 s of Table 1 through fmpy.

    python benchmarks/bench_fmu.py [--fmu dist/GearTransmission.fmu] [--quick | --smoke]

1. Step cost: setReal(3 torques) + doStep + getReal(10 outputs) under fmpy's FMU2Slave, for the
   GearTransmission FMU (memory solver, Table 1, balanced load, h = 1e-5 s) and for a trivial
   pythonfmu FMU with the same 3 inputs and 10 outputs whose do_step does nothing, built here with
   pythonfmu from benchmarks/FracgearBenchTrivial.py. Both FMUs live in this process and are stepped in
   alternating blocks; the cost per step is the median over the blocks, the ratio is that of the
   medians (the median of the per-round ratios is reported too). The same is done for the bare
   calls (doStep alone, setReal alone, getReal alone) and for the library stepper's step() alone,
   which shows where the time goes.
2. 1 s of the Table 1 gearbox at a 1e-5 s communication step (1e5 steps): (a) the FMU2Slave loop
   a master would run (instantiate, initialise, 1e5 × set/doStep/get, outputs kept in an array),
   interleaved with the same loop over the trivial FMU (the floor of the bridge under the same
   machine load), (b) fmpy.simulate_fmu with the same step and output interval.

The FMU runs its bundled copy of the library, under the FMU's private package name; the library
step measured beside it is that copy's. The script imports nothing of fracgear itself: the fmpy
driver, fracgear/tooling/fmpy_driver.py, is loaded by its path (it imports nothing of fracgear).
"""
from __future__ import annotations

import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
INPUTS = ("tau_in", "tau_mid", "tau_out")
OUTPUTS = ("theta_in", "theta_mid", "theta_out", "omega_in", "omega_mid", "omega_out",
           "delta_1", "delta_2", "F_mesh_1", "F_mesh_2")
TRIVIAL_NAME = "FracgearBenchTrivial"
TAU = (100.0, 0.0, -100.0 * (72 / 51) * (73 / 19))   # balanced Table 1 load (ratio of the base radii)
H = 1e-5

MODES = {"full": dict(block=4000, rounds=15, one_second_repeats=3, simulate_fmu=True),
         "quick": dict(block=2000, rounds=7, one_second_repeats=1, simulate_fmu=True),
         "smoke": dict(block=200, rounds=2, one_second_repeats=0, simulate_fmu=False)}



def log(msg):
    print(msg, flush=True)


def build_trivial(dest: Path) -> Path:
    """Build the trivial FMU (benchmarks/FracgearBenchTrivial.py) with pythonfmu."""
    from pythonfmu.builder import FmuBuilder
    with tempfile.TemporaryDirectory(prefix="trivial_fmu_") as tmp:
        built = FmuBuilder.build_FMU(HERE / f"{TRIVIAL_NAME}.py", dest=tmp)
        dest.mkdir(parents=True, exist_ok=True)
        target = dest / built.name
        shutil.move(str(built), str(target))
    return target


def fmpy_driver():
    """fracgear/tooling/fmpy_driver.py as a module of its own (without importing fracgear)."""
    import importlib.util
    if "fmpy_driver" not in sys.modules:
        path = ROOT / "fmu_src" / "fracgear" / "tooling" / "fmpy_driver.py"
        spec = importlib.util.spec_from_file_location("fmpy_driver", path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        sys.modules["fmpy_driver"] = module
    return sys.modules["fmpy_driver"]


class Slave:
    """A GearTransmission-like FMU through fracgear.tooling.fmpy_driver, initialised, with the value references
    of the inputs and outputs; the timed loops call fmpy's FMU2Slave (``fmu``) directly."""

    def __init__(self, path: Path, name: str, start_values: dict | None = None):
        self.instance = fmpy_driver().Instance(path, logging=False, name=name).initialize(**(start_values or {}))
        self.fmu = self.instance.fmu
        self.inputs = [self.instance.vr[n] for n in INPUTS]
        self.outputs = [self.instance.vr[n] for n in OUTPUTS]
        self.t = 0.0

    def close(self):
        self.instance.close()

    # one block of k communication steps of each kind; returns seconds per step
    def full_steps(self, k, tau=TAU, h=H):
        fmu, ins, outs, t = self.fmu, self.inputs, self.outputs, self.t
        tau = list(tau)
        t0 = time.perf_counter()
        for _ in range(k):
            fmu.setReal(ins, tau)
            fmu.doStep(t, h)
            fmu.getReal(outs)
            t += h
        dt = time.perf_counter() - t0
        self.t = t
        return dt / k

    def do_steps(self, k, h=H):
        fmu, t = self.fmu, self.t
        t0 = time.perf_counter()
        for _ in range(k):
            fmu.doStep(t, h)
            t += h
        dt = time.perf_counter() - t0
        self.t = t
        return dt / k

    def set_only(self, k, tau=TAU):
        fmu, ins, tau = self.fmu, self.inputs, list(tau)
        t0 = time.perf_counter()
        for _ in range(k):
            fmu.setReal(ins, tau)
        return (time.perf_counter() - t0) / k

    def get_only(self, k):
        fmu, outs = self.fmu, self.outputs
        t0 = time.perf_counter()
        for _ in range(k):
            fmu.getReal(outs)
        return (time.perf_counter() - t0) / k


def step_costs(gear: Slave, trivial: Slave, stepper, mode: dict) -> dict:
    """Interleaved blocks; median seconds per call for each (FMU, call kind)."""
    import numpy as np
    k, rounds = mode["block"], mode["rounds"]
    tau_arr = np.array(TAU)
    kinds = {
        "set+doStep+get": lambda s: s.full_steps(k),
        "doStep": lambda s: s.do_steps(k),
        "setReal(3)": lambda s: s.set_only(k),
        "getReal(10)": lambda s: s.get_only(k),
    }
    samples = {(f, kind): [] for f in ("gear", "trivial") for kind in kinds}
    samples[("library", "stepper.step")] = []
    ratios = []
    for kind_fn in kinds.values():        # warm-up
        kind_fn(gear), kind_fn(trivial)
    for r in range(rounds):
        for kind, fn in kinds.items():
            order = (gear, trivial) if r % 2 == 0 else (trivial, gear)
            for s in order:
                samples[("gear" if s is gear else "trivial", kind)].append(fn(s))
        ratios.append(samples[("gear", "set+doStep+get")][-1] / samples[("trivial", "set+doStep+get")][-1])
        t0 = time.perf_counter()
        for _ in range(k):
            stepper.step(H, tau_arr)
        samples[("library", "stepper.step")].append((time.perf_counter() - t0) / k)
    med = {f"{f}/{kind}": statistics.median(v) * 1e6 for (f, kind), v in samples.items()}
    out = {"block": k, "rounds": rounds, "median_us": med,
           "samples_us": {f"{f}/{kind}": [x * 1e6 for x in v] for (f, kind), v in samples.items()},
           "ratio": med["gear/set+doStep+get"] / med["trivial/set+doStep+get"],
           "ratio_median_of_rounds": statistics.median(ratios),
           "ratio_doStep": med["gear/doStep"] / med["trivial/doStep"]}
    return out


def _loop(path: Path, n: int):
    """Instantiate, initialise and run n × (setReal, doStep, getReal), keeping the outputs in a
    preallocated array as a master would (a growing list of lists costs the host GC time): seconds, last row."""
    import numpy as np
    rec = np.empty((n, len(OUTPUTS)))
    t0 = time.perf_counter()
    s = Slave(path, "one_second")
    fmu, ins, outs = s.fmu, s.inputs, s.outputs
    tau = list(TAU)
    for i in range(n):
        fmu.setReal(ins, tau)
        fmu.doStep(i * H, H)
        rec[i] = fmu.getReal(outs)
    dt = time.perf_counter() - t0
    s.close()
    return dt, rec[-1].tolist()


def one_second(fmu_path: Path, trivial_path: Path, repeats: int, use_simulate_fmu: bool) -> dict:
    """1 s of Table 1 at h = 1e-5 through fmpy: the FMU2Slave loop (and, interleaved, the same loop over
    the trivial FMU: the bridge's floor under the same load) and fmpy.simulate_fmu."""
    n = int(round(1.0 / H))
    loop_times, trivial_times, sim_times, last = [], [], [], None
    for _ in range(repeats):
        dt, last = _loop(fmu_path, n)
        loop_times.append(dt)
        trivial_times.append(_loop(trivial_path, n)[0])
        if use_simulate_fmu:
            from fmpy import simulate_fmu
            t0 = time.perf_counter()
            res = simulate_fmu(str(fmu_path), stop_time=1.0, step_size=H, output_interval=H,
                               start_values={"tau_in": TAU[0], "tau_mid": TAU[1], "tau_out": TAU[2]})
            sim_times.append(time.perf_counter() - t0)
            assert len(res) >= n, len(res)
    out = {"steps": n, "fmu2slave_loop_s": loop_times,
           "fmu2slave_loop_median_s": statistics.median(loop_times) if loop_times else None,
           "trivial_loop_s": trivial_times,
           "trivial_loop_median_s": statistics.median(trivial_times) if trivial_times else None,
           "final_outputs": dict(zip(OUTPUTS, last, strict=True)) if last else None,
           "loadavg": list(os.getloadavg())}
    if sim_times:
        out["simulate_fmu_s"] = sim_times
        out["simulate_fmu_median_s"] = statistics.median(sim_times)
    return out


def main(argv=None) -> int:
    from _common import finish, fmu_bench_arguments, machine_info, shown_path  # no fracgear import
    args, mode_name = fmu_bench_arguments(__doc__, argv)
    mode = MODES[mode_name]
    if not args.fmu.exists():
        log(f"bench_fmu: {args.fmu} does not exist (build it: make fmus / python build_fmu.py)")
        return 2
    assert "fracgear" not in sys.modules
    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="bench_fmu_") as tmp:
        trivial_path = build_trivial(Path(tmp))
        gear = Slave(args.fmu.resolve(), "gear")
        trivial = Slave(trivial_path, "trivial")
        fracgear = next(m for n, m in sys.modules.items() if n.startswith("_fracgear_fmu_") and "." not in n)
        stepper = fracgear.make_stepper(fracgear.GearTrain(), "memory")   # the FMU's bundled copy
        log(f"bench_fmu ({mode_name}): {args.fmu.name} runs fracgear from {Path(fracgear.__file__).parent}")
        costs = step_costs(gear, trivial, stepper, mode)
        gear.close()
        trivial.close()
        m = costs["median_us"]
        for key in sorted(m):
            log(f"  {key:32s} {m[key]:8.2f} us")
        log(f"  ratio GearTransmission / trivial (set+doStep+get): {costs['ratio']:.2f} "
            f"(median of rounds {costs['ratio_median_of_rounds']:.2f}; target <= 1.5)")
        results = {"mode": mode_name, "machine": machine_info(), "fmu": shown_path(args.fmu), "h": H,
                   "tau": TAU, "bundled_fracgear": "/".join(Path(fracgear.__file__).parent.parts[-2:]),
                   "step_cost": costs}
        if mode["one_second_repeats"]:
            one = one_second(args.fmu.resolve(), trivial_path, mode["one_second_repeats"], mode["simulate_fmu"])
            results["one_second"] = one
            sim = one.get("simulate_fmu_median_s")
            log(f"  1 s of Table 1 at h = 1e-5 (1e5 steps): FMU2Slave loop {one['fmu2slave_loop_median_s']:.2f} s"
                + (f", fmpy.simulate_fmu {sim:.2f} s" if sim is not None else "")
                + f" (target <= 5 s); the same loop over the trivial FMU {one['trivial_loop_median_s']:.2f} s")
    return finish("bench_fmu", "fmu", mode_name, results, args.out, t_start)


if __name__ == "__main__":
    sys.exit(main())
