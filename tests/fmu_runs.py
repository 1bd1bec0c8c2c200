"""Runs of the built FMUs in a fresh process, for tests/test_fmu_state.py, test_fmu_instances.py,
test_fmu_vs_library.py and battery.py.

    python tests/fmu_runs.py separate '{"fmi2": "X.fmu", "fmi3": "Y.fmu"}'
    python tests/fmu_runs.py continue jobs.json
    python tests/fmu_runs.py bundled X.fmu T

``separate``: each configuration of :data:`CONFIGS` one after the other (each instance freed
before the next is created); ``continue``: each job restores a serialised FMU state into a fresh
instance and continues; ``bundled``: fmpy.simulate_fmu for T seconds in a process that has not
imported fracgear, reporting which fracgear ran. Prints one line "@@" + JSON and exits normally.
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path


def torque(k, seed):
    """A torque history that changes every step (so the solver memory matters)."""
    return 100.0 + 30.0 * math.sin(0.7 * k + seed) + 5.0 * math.cos(3.1 * k * (seed + 1))


# Five configurations: FMI 2.0 and 3.0, all solvers, different parameters and step sizes.
CONFIGS = [
    dict(kind="fmi2", values={}, h=1e-5, seed=0),
    dict(kind="fmi2", values={"J_1": 0.003, "alpha_1": 0.3, "tolerance": 1e-8}, h=1e-5, seed=1),
    dict(kind="fmi2", values={"solver": "reference", "alpha_2": 0.7}, h=1e-5, seed=2),
    dict(kind="fmi3", values={"solver": "modal", "c_alpha_1": 1e6, "c_alpha_2": 1e6}, h=1e-5, seed=3),
    dict(kind="fmi3", values={"start_quasi_static": True, "tau_in": 80.0, "z_4": 70}, h=2e-5, seed=4),
]
N_STEPS = 40


def run(*args, timeout=300):
    """This script in a fresh process (it must also exit cleanly); its JSON result.

    The child inherits the environment unchanged: results are compared bit for bit, and a BLAS
    with another number of threads rounds the solvers' matrix products differently.
    """
    env = dict(os.environ)
    here = Path(__file__).resolve()
    proc = subprocess.run([sys.executable, str(here), *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, env=env, cwd=str(here.parent))
    lines = [x for x in proc.stdout.splitlines() if x.startswith("@@")]
    assert proc.returncode == 0 and lines, proc.stdout[-3000:] + proc.stderr[-3000:]
    return json.loads(lines[-1][2:])


def separate(paths: dict) -> list:
    from fracgear.tooling.fmpy_driver import Instance
    out = []
    for c in CONFIGS:
        g = Instance(paths[c["kind"]], name="separate")
        g.initialize(**c["values"])
        rows = []
        for k in range(N_STEPS):
            g.set(tau_in=torque(k, c["seed"]), tau_out=-258.4)
            rows.append([float(x) for x in g.step(c["h"])])
        g.close()
        out.append(rows)
    return out


def continue_jobs(jobs: list) -> list:
    from fracgear.tooling.fmpy_driver import Instance
    out = []
    for job in jobs:
        g = Instance(job["path"], name="fresh")
        if job["init"] is not None:         # an instance initialised with other parameters
            g.initialize(**job["init"])
        g.restore(g.deserialize(bytes.fromhex(job["state"])), time=job["time"])
        rows = []
        for k in range(job["k0"], job["k0"] + job["n"]):
            g.set(tau_in=torque(k, 1), tau_out=-258.4)
            rows.append([float(x) for x in g.step(job["h"])])
        bad = [m for m in g.messages if m[0] > 1]
        g.close()
        out.append({"rows": rows, "bad": bad})
    return out


def bundled(path: str, t_end: float) -> dict:
    from fmpy import simulate_fmu
    r = simulate_fmu(path, stop_time=t_end, output_interval=t_end / 8,
                     start_values={"tau_in": 100.0, "tau_out": -542.4})
    copies = [m.__file__ for n, m in sys.modules.items() if n.startswith("_fracgear_fmu_") and "." not in n]
    return {"fracgear": copies[0], "imported_fracgear": "fracgear" in sys.modules, "F_mesh_1": float(r["F_mesh_1"][-1])}


if __name__ == "__main__":
    what, arg = sys.argv[1:3]
    if what == "bundled":
        result = bundled(arg, float(sys.argv[3]))
    elif what == "separate":
        result = separate(json.loads(arg))
    else:
        with open(arg, encoding="utf-8") as f:
            result = continue_jobs(json.load(f))
    print("@@" + json.dumps(result), flush=True)
