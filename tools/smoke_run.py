#!/usr/bin/env python3
"""Smoke run of a built FMU or of the drive-gear-load system, in a fresh process (build_fmu.py step 3).

    python tools/smoke_run.py dist/GearTransmission.fmu       # a few steps under fmpy.simulate_fmu
    python tools/smoke_run.py dist/DriveGearLoad.ssp dist/OspSystemStructure.xml

The gear runs 0.2 ms with a driving and a load torque, a machine 2 ms at a shaft speed of 20 rad/s;
the system 20 steps under fmpy.ssp and under libcosim (from the SSP and from the OSP file), which
must agree. Prints one line "smoke run ok: ..." and exits 0, or names what is wrong and exits 1.
The FMU runs its bundled copy of fracgear, under its private name (build_fmu.bundled_package).
"""
from __future__ import annotations

import math
import sys

# the sign of the torque a machine gives at the smoke run's shaft speed
MACHINE_SIGN = {"DriveMotor": 1.0, "LoadMachine": -1.0}


def gear(path: str) -> str:
    from fmpy import simulate_fmu
    r = simulate_fmu(path, stop_time=2e-4, output_interval=1e-5, start_values={"tau_in": 100.0, "tau_out": -542.4})
    last = r[-1]
    names = r.dtype.names
    if not ("F_mesh_1" in names and "theta_out" in names):
        raise AssertionError(f"outputs missing: {names}")
    if not all(math.isfinite(float(last[n])) for n in names) or abs(float(last["time"]) - 2e-4) > 1e-12:
        raise AssertionError(f"last row not finite or not at t = 2e-4 s: {last}")
    if not float(last["F_mesh_1"]) > 0.0:
        raise AssertionError(f"F_mesh_1 should be positive under a driving torque: {last}")
    return ", ".join(f"{n}={float(last[n]):.6g}" for n in ("omega_in", "F_mesh_1", "F_mesh_2"))


def machine(path: str, sign: float) -> str:
    from fmpy import simulate_fmu
    r = simulate_fmu(path, stop_time=2e-3, output_interval=1e-4, start_values={"omega": 20.0})
    last = r[-1]
    tau = float(last["tau"])
    if abs(float(last["time"]) - 2e-3) > 1e-12 or not (math.isfinite(tau) and sign * tau > 0):
        raise AssertionError(f"expected a finite torque of sign {sign:+g} at t = 2e-3 s: {last}")
    return f"tau={float(last['tau']):.6g}"


def system(ssp: str, osp: str, n: int = 20) -> str:
    import numpy as np
    from fmpy.ssp.simulation import simulate_ssp
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    from fracgear.tooling.system import fmpy_parameter_set
    r = simulate_ssp(ssp, stop_time=n * 1e-5 - 1e-12, step_size=1e-5, parameter_set=fmpy_parameter_set(ssp))
    ref = np.array([r["gear.omega_in"][-1], r["drive.tau"][-1], r["load.tau"][-1]])
    log_output_level(CosimLogLevel.ERROR)
    for ex in (CosimExecution.from_ssp_file(ssp, step_size=10_000), CosimExecution.from_osp_config_file(osp)):
        idx = {name: ex.slave_index_from_instance_name(name) for name in ("drive", "gear", "load")}
        vr = {(c, v.name.decode()): v.reference for c, i in idx.items() for v in ex.slave_variables(i)}
        obs = CosimObserver.create_last_value()
        ex.add_observer(obs)
        if not ex.step(step_count=n):
            raise AssertionError("libcosim step failed")
        got = np.array([obs.last_real_values(idx[c], [vr[c, v]])[0]
                        for c, v in (("gear", "omega_in"), ("drive", "tau"), ("load", "tau"))])
        if not np.allclose(got, ref, rtol=1e-9, atol=0):
            raise AssertionError(f"libcosim {got} != fmpy.ssp {ref}")
    if not (ref[0] > 0.0 and ref[1] > 0.0):
        raise AssertionError(f"the drive should accelerate the train: {ref}")
    return f"fmpy.ssp = libcosim (SSP, OSP) after {n} steps: omega_in={ref[0]:.6g} drive.tau={ref[1]:.6g}"


def main(argv) -> int:
    if len(argv) == 2:
        text = system(*argv)
    elif len(argv) == 1:
        from fmpy import read_model_description
        name = read_model_description(argv[0]).modelName
        text = machine(argv[0], MACHINE_SIGN[name]) if name in MACHINE_SIGN else gear(argv[0])
    else:
        print(__doc__, file=sys.stderr)
        return 2
    print(f"smoke run ok: {text}")
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main(sys.argv[1:]))
    except AssertionError as e:
        print(f"smoke run FAILED: {e}")
        sys.exit(1)
