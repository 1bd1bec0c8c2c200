#!/usr/bin/env python3
"""Long run of the GearTransmission FMU: memory (RSS) and time per step over many steps.

    python benchmarks/long_run.py --via fmpy --steps 1000000          # FMI 2.0 FMU through fmpy's FMU2Slave
    python benchmarks/long_run.py --via fmpy3 --steps 1000000         # FMI 3.0 FMU through fmpy's FMU3Slave
    python benchmarks/long_run.py --via slave --steps 1000000         # the slave class in-process (no FMI bridge)
    python benchmarks/long_run.py --via libcosim --steps 100000       # FMI 2.0 FMU in libcosim (override manipulator)
    python benchmarks/long_run.py --via libcosim-constant --steps 100000   # ... torques set once
    python benchmarks/long_run.py ... --json                          # one JSON line (used by the tests)

Every communication step sets new torques (a slow sine around the Table 1 operating point plus a
step-to-step ripple, so the solver memory is exercised), steps 10 µs with the memory solver and
reads all ten outputs. Every 1000 steps the FMU state is taken, restored and freed, every 50000
steps it is serialised and deserialised as well, so that the state paths are part of the leak
check (libcosim: no state calls). RSS (VmRSS) and its peak (VmHWM) come from /proc/self/status:
the baseline is taken after a warm-up block, "growth" is the final peak minus that baseline.
The time per step is reported for every block; "drift" is the mean of the last three blocks over
the mean of the first three.
"""
from __future__ import annotations

import argparse
import gc
import json
import math
import os
import sys
import time
from pathlib import Path

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

ROOT = Path(__file__).resolve().parents[1]
OUTPUTS = ("theta_in", "theta_mid", "theta_out", "omega_in", "omega_mid", "omega_out",
           "delta_1", "delta_2", "F_mesh_1", "F_mesh_2")
H = 1e-5


def rss_mb() -> tuple[float, float]:
    """(VmRSS, VmHWM) of this process in MB."""
    vals = {}
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(("VmRSS:", "VmHWM:")):
                k, v = line.split(":")
                vals[k] = int(v.split()[0]) / 1024.0
    return vals["VmRSS"], vals["VmHWM"]


def torques(k: int) -> tuple[float, float, float]:
    tau_in = 100.0 + 20.0 * math.sin(2 * math.pi * k / 5000.0) + 1.0 * math.sin(1.7 * k)
    return tau_in, 0.0, -258.4


# --- drivers: each returns (step(k), state_cycle(serialise), close(), last outputs())
def driver_slave():
    from GearTransmission import GearTransmission  # the FMI 2.0 slave class (fmu_src/, installed)

    from fracgear.fmi.state_codec import state_from_bytes, state_to_bytes

    g = GearTransmission(instance_name="long-run", resources=None)
    vr_tau = [g.value_reference(n) for n in ("tau_in", "tau_mid", "tau_out")]
    vr_out = [g.value_reference(n) for n in OUTPUTS]
    g.setup_experiment(0.0)
    g.enter_initialization_mode()
    g.exit_initialization_mode()
    clock = [0.0]

    def step(k):
        g.set_real(vr_tau, torques(k))
        ok = g.do_step(clock[0], H)
        if not ok:
            raise RuntimeError(f"doStep failed at step {k}: {[m.msg for m in g.log_queue]}")
        clock[0] += H
        return g.get_real(vr_out)

    def state_cycle(serialise):
        s = g.get_fmu_state()
        if serialise:
            s = state_from_bytes(state_to_bytes(s))
        g.set_fmu_state(s)
        del g.log_queue[:]      # in-process there is no C++ side that drains the queue

    return step, state_cycle, lambda: None


def _fmpy_slave(kind):
    from fmpy import extract, read_model_description
    name = "GearTransmission.fmu" if kind == "fmi2" else "GearTransmission_fmi3.fmu"
    fmu = os.environ.get("FRACGEAR_FMU_DIR")
    fmu = Path(fmu) / name if fmu else ROOT / "dist" / name
    if not fmu.exists():
        sys.exit(f"{fmu} not found: build it first (python build_fmu.py) or set FRACGEAR_FMU_DIR")
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzip = extract(str(fmu))
    args = dict(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                instanceName="long-run")
    if kind == "fmi2":
        from fmpy.fmi2 import FMU2Slave
        f = FMU2Slave(**args)
        f.instantiate()
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        set_, get_ = f.setReal, f.getReal
        deser = f.deSerializeFMUstate
        get_state, set_state, free_state, ser = f.getFMUstate, f.setFMUstate, f.freeFMUstate, f.serializeFMUstate
    else:
        from fmpy.fmi3 import FMU3Slave
        f = FMU3Slave(**args)
        f.instantiate()
        f.enterInitializationMode(startTime=0.0)
        set_, get_ = f.setFloat64, f.getFloat64
        deser = f.deserializeFMUState
        get_state, set_state, free_state, ser = f.getFMUState, f.setFMUState, f.freeFMUState, f.serializeFMUState
    f.exitInitializationMode()
    vr_tau = [vr[n] for n in ("tau_in", "tau_mid", "tau_out")]
    vr_out = [vr[n] for n in OUTPUTS]
    clock = [0.0]

    def step(k):
        set_(vr_tau, torques(k))
        f.doStep(clock[0], H)        # raises FMICallException on failure
        clock[0] += H
        return get_(vr_out)

    def state_cycle(serialise):
        s = get_state()
        if serialise:
            s2 = deser(ser(s))
            free_state(s)
            s = s2
        set_state(s)
        free_state(s)

    def close():
        f.terminate()
        f.freeInstance()

    return step, state_cycle, close


def driver_libcosim(constant_inputs=False):
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    fmu = os.environ.get("FRACGEAR_FMU_DIR")
    fmu = Path(fmu) / "GearTransmission.fmu" if fmu else ROOT / "dist" / "GearTransmission.fmu"
    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_step_size(step_size=int(round(H * 1e9)))
    idx = ex.add_local_slave(CosimLocalSlave(fmu_path=str(fmu), instance_name="gear"))
    vr = {v.name.decode(): v.reference for v in ex.slave_variables(idx)}
    manip = CosimManipulator.create_override()
    ex.add_manipulator(manip)
    if constant_inputs:
        manip.slave_real_values(idx, [vr["tau_in"], vr["tau_out"]], [100.0, -258.4])
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    vr_tau = [vr[n] for n in ("tau_in", "tau_mid", "tau_out")]
    vr_out = [vr[n] for n in OUTPUTS]

    def step(k):
        if not constant_inputs:
            manip.slave_real_values(idx, vr_tau, list(torques(k)))
        if not ex.step(step_count=1):
            raise RuntimeError(f"libcosim step failed at step {k}")
        return obs.last_real_values(idx, vr_out)

    return step, None, lambda: None


def run(via: str, steps: int, block: int) -> dict:
    if via == "slave":
        step, state_cycle, close = driver_slave()
    elif via in ("fmpy", "fmpy3"):
        step, state_cycle, close = _fmpy_slave("fmi2" if via == "fmpy" else "fmi3")
    elif via in ("libcosim", "libcosim-constant"):
        step, state_cycle, close = driver_libcosim(constant_inputs=via == "libcosim-constant")
    else:
        raise SystemExit(f"unknown --via {via}")
    warm = min(10_000, steps // 10)
    for k in range(warm):
        step(k)
    if state_cycle:
        state_cycle(True)
    gc.collect()
    rss0, hwm0 = rss_mb()
    blocks, rss_trace = [], []
    finite = True
    k = warm
    end = warm + steps
    t_total = time.perf_counter()
    while k < end:
        n = min(block, end - k)
        t0 = time.perf_counter()
        for j in range(k, k + n):
            out = step(j)
            if state_cycle and j % 1000 == 0:
                state_cycle(j % 50_000 == 0)
        blocks.append((time.perf_counter() - t0) / n * 1e6)
        finite &= all(math.isfinite(x) for x in out)
        rss_trace.append(round(rss_mb()[0], 2))
        k += n
    t_total = time.perf_counter() - t_total
    rss1, hwm1 = rss_mb()
    close()
    head = sum(blocks[:3]) / len(blocks[:3])
    tail = sum(blocks[-3:]) / len(blocks[-3:])
    return {
        "via": via, "steps": steps, "block": block, "seconds": round(t_total, 2),
        "us_per_step_blocks": [round(b, 2) for b in blocks], "us_per_step_mean": round(t_total / steps * 1e6, 2),
        "drift": round(tail / head, 3), "rss_baseline_mb": round(rss0, 2), "rss_end_mb": round(rss1, 2),
        "hwm_end_mb": round(hwm1, 2), "rss_growth_mb": round(hwm1 - rss0, 2), "rss_trace_mb": rss_trace,
        "outputs_finite": finite, "last_outputs": list(out),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--via", default="fmpy", choices=["fmpy", "fmpy3", "slave", "libcosim", "libcosim-constant"],
                    help="libcosim-constant: no override manipulator call per step (torques set once)")
    ap.add_argument("--steps", type=int, default=1_000_000)
    ap.add_argument("--block", type=int, default=100_000, help="steps per timing/RSS sample")
    ap.add_argument("--json", action="store_true", help="print one JSON line")
    args = ap.parse_args(argv)
    r = run(args.via, args.steps, min(args.block, args.steps))
    if args.json:
        print(json.dumps(r))
    else:
        print(f"{r['via']}: {r['steps']} steps in {r['seconds']} s, {r['us_per_step_mean']} us/step")
        print(f"  time per step per block (us): {r['us_per_step_blocks']}  drift (last/first) {r['drift']}")
        print(f"  RSS baseline {r['rss_baseline_mb']} MB, end {r['rss_end_mb']} MB, peak {r['hwm_end_mb']} MB "
              f"-> growth {r['rss_growth_mb']} MB")
        print(f"  RSS per block (MB): {r['rss_trace_mb']}")
        print(f"  outputs finite: {r['outputs_finite']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
