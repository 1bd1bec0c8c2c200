"""Reliability of the built FMUs in an importer's process: exact rollback and serialisation (also
into a fresh process), independence of several instances stepped interleaved (fmpy and
libcosim), the error state with logging off, and what fmpy's simulate_fmu makes of a failure.
The bad-parameter/bad-input battery is in test_reliability_battery.py (one process per case)."""
from __future__ import annotations

import json
import math
import os
import random
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmu_runs import CONFIGS, N_STEPS, torque

HERE = Path(__file__).resolve().parent
ENV = {**os.environ, **{v: os.environ.get(v, "1") for v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS",
                                                               "MKL_NUM_THREADS")}}
OUTPUTS = ("theta_in", "theta_mid", "theta_out", "omega_in", "omega_mid", "omega_out",
           "delta_1", "delta_2", "F_mesh_1", "F_mesh_2")


def run_helper(*args, timeout=300):
    """tests/fmu_runs.py in a fresh process (it must also exit cleanly); its JSON result."""
    proc = subprocess.run([sys.executable, str(HERE / "fmu_runs.py"), *map(str, args)], capture_output=True,
                          text=True, timeout=timeout, env=ENV, cwd=str(HERE))
    lines = [x for x in proc.stdout.splitlines() if x.startswith("@@")]
    assert proc.returncode == 0 and lines, proc.stdout[-3000:] + proc.stderr[-3000:]
    return json.loads(lines[-1][2:])


def test_interleaved_instances_match_separate_runs(fmu2, fmu3, open_fmu):
    paths = {"fmi2": fmu2, "fmi3": fmu3}
    separate = run_helper("separate", json.dumps({k: str(v) for k, v in paths.items()}))
    inst = [open_fmu(paths[c["kind"]], name=f"inter{i}") for i, c in enumerate(CONFIGS)]
    for g, c in zip(inst, CONFIGS):
        g.initialize(**c["values"])
    rows = [[] for _ in CONFIGS]
    order = list(range(len(CONFIGS)))
    rng = random.Random(7)
    for k in range(N_STEPS):
        rng.shuffle(order)                       # a different interleaving every step
        for i in order:
            g, c = inst[i], CONFIGS[i]
            g.set(tau_in=torque(k, c["seed"]), tau_out=-258.4)
            if k % 9 == 4 and i == 0:            # state traffic on one instance must not disturb the others
                s = g.state()
                g.restore(g.deserialize(g.serialize(s)))
                g.free_state(s)
            rows[i].append(g.step(c["h"]))
    for i, c in enumerate(CONFIGS):
        assert np.array_equal(np.array(rows[i]), np.array(separate[i])), (i, c)
        assert not [m for m in inst[i].messages if m[0] > 1], inst[i].messages


def _cosim_run(fmu2, setups, steps, interleave_executions=False):
    """setups: list of initial-value dicts; one slave each, in one execution (or one execution
    each, stepped alternately). Returns per slave the outputs after every step."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    import conftest  # tests/conftest.py

    log_output_level(CosimLogLevel.ERROR)
    n_ex = len(setups) if interleave_executions else 1
    exs = [CosimExecution.from_step_size(step_size=10_000) for _ in range(n_ex)]
    obs = [CosimObserver.create_last_value() for _ in range(n_ex)]
    slaves = []
    for i, values in enumerate(setups):
        e = i if interleave_executions else 0
        ex = exs[e]
        idx = ex.add_local_slave(CosimLocalSlave(fmu_path=str(fmu2), instance_name=f"gear{i}"))
        vr = {v.name.decode(): v for v in ex.slave_variables(idx)}
        conftest.libcosim_initial_values(ex, idx, vr, values)
        slaves.append((e, idx, [vr[n].reference for n in OUTPUTS]))
    for ex, o in zip(exs, obs):
        ex.add_observer(o)
    rows = [[] for _ in setups]
    for _ in range(steps):
        for ex in exs:
            assert ex.step(step_count=1)
        for i, (e, idx, refs) in enumerate(slaves):
            rows[i].append(obs[e].last_real_values(idx, refs))
    return [np.array(r) for r in rows]


COSIM_SETUPS = [
    {"tau_in": 100.0, "tau_out": -258.4},
    {"tau_in": 50.0, "tau_out": -100.0, "J_4": 0.02, "tolerance": 1e-8, "z_1": 50},
    {"tau_in": -20.0, "tau_mid": 3.0, "solver": "modal", "c_alpha_1": 1e6, "c_alpha_2": 1e6},
]


def test_libcosim_instances_match_separate_fmpy_runs(fmu2, open_fmu):
    steps = 30
    together = _cosim_run(fmu2, COSIM_SETUPS, steps)                       # one execution, 3 slaves
    apart = _cosim_run(fmu2, COSIM_SETUPS, steps, interleave_executions=True)   # 3 executions
    for i, values in enumerate(COSIM_SETUPS):
        assert np.array_equal(together[i], apart[i]), i
        g = open_fmu(fmu2, name=f"alone{i}")
        g.initialize(**values)
        alone = np.array([g.step(1e-5) for _ in range(steps)])
        if values.get("solver") == "modal":
            # libcosim's step sizes (differences of nanosecond time points in seconds) differ from
            # 1e-5 in the last bit now and then; the modal solver evaluates at the exact times
            assert np.allclose(together[i], alone, rtol=1e-12, atol=0), i
        else:   # the memory solver's propagator is keyed on the step rounded to 12 digits
            assert np.array_equal(together[i], alone), i


# --- state: rollback and serialisation -----------------------------------------------------------
STEP_SIZES = (1e-5, 2e-5, 7.5e-6)


@pytest.mark.parametrize("solver", ["memory", "modal", "reference"])
def test_rollback_to_any_of_many_saved_states_is_exact(fmu_path, open_fmu, solver):
    values = {"solver": solver}
    if solver == "reference":
        values["alpha_1"] = 0.4
    g = open_fmu(fmu_path)
    g.initialize(**values)
    n = 30
    hs = [1e-5 if solver == "reference" else STEP_SIZES[k % 3] for k in range(n)]
    saved, rows = {}, []
    for k in range(n):
        if k % 5 == 0:
            saved[k] = (g.state(), g.time)
        g.set(tau_in=torque(k, 0), tau_out=-258.4)
        rows.append(g.step(hs[k]))
    rows = np.array(rows)
    for k in sorted(saved, reverse=True):      # latest first, then further and further back
        state, t = saved[k]
        data = g.serialize(state)
        for restore in (state, g.deserialize(data)):
            g.restore(restore, time=t)
            again = []
            for j in range(k, n):
                g.set(tau_in=torque(j, 0), tau_out=-258.4)
                again.append(g.step(hs[j]))
            assert np.array_equal(np.array(again), rows[k:]), (solver, k)
    assert not [m for m in g.messages if m[0] > 1], g.messages


def test_serialised_state_continues_exactly_in_a_fresh_process(fmu2, fmu3, open_fmu, tmp_path):
    jobs, expected = [], []
    for path in (fmu2, fmu3):
        for values in ({"J_2": 0.004, "alpha_2": 0.35}, {"solver": "modal"},
                       {"solver": "reference", "c_alpha_1": 1e6}):
            g = open_fmu(path, name="origin")
            g.initialize(**values)
            for k in range(12):
                g.set(tau_in=torque(k, 1), tau_out=-258.4)
                g.step(1e-5)
            data, t = g.serialize(g.state()), g.time
            rows = []
            for k in range(12, 27):
                g.set(tau_in=torque(k, 1), tau_out=-258.4)
                rows.append(g.step(1e-5))
            for init in (None, {"J_1": 0.0025, "solver": "memory"}):
                jobs.append({"path": str(path), "init": init, "state": data.hex(), "time": t, "k0": 12,
                             "n": 15, "h": 1e-5})
                expected.append(np.array(rows))
    (tmp_path / "jobs.json").write_text(json.dumps(jobs))
    got = run_helper("continue", tmp_path / "jobs.json")
    for job, exp, res in zip(jobs, expected, got):
        assert not res["bad"], res["bad"]
        assert np.array_equal(np.array(res["rows"]), exp), (job["path"], job["init"])


# --- the error state through fmpy ---------------------------------------------------------------
def test_error_state_with_logging_off(fmu_path, open_fmu):
    """With logging off nothing may get lost: the failure still shows in the doStep status."""
    g = open_fmu(fmu_path, logging=False)
    g.initialize(tau_in=100.0)
    g.step(1e-5)
    state, t = g.state(), g.time
    g.set(c_1=1e9)                                  # a fixed parameter after initialisation
    with pytest.raises(FMICallException) as e:
        g.step(1e-5)
    assert e.value.status == (3 if g.fmi3 else 2)
    g.restore(state, time=t)                        # the way out: restore a valid state
    g.step(1e-5)
    assert g.get("c_1") == 3.45e9


def test_fmpy_simulate_fmu_with_an_invalid_parameter(fmu2, fmu3):
    """What fmpy's high-level simulate_fmu makes of a failure (docs/reliability.md): an invalid
    parameter raises in both versions (FMI 2.0 from exitInitializationMode, FMI 3.0 from doStep);
    a failed step ends an FMI 2.0 result there (pythonfmu's Discard reads as "terminated"), FMI
    3.0 raises."""
    from fmpy import simulate_fmu
    for path, call in ((fmu3, "fmi3DoStep"), (fmu2, "fmi2ExitInitializationMode")):
        with pytest.raises(FMICallException, match=call):
            simulate_fmu(str(path), stop_time=1e-4, output_interval=1e-5, start_values={"J_1": -1.0})
    ok = simulate_fmu(str(fmu2), stop_time=1e-4, output_interval=1e-5, start_values={"J_1": 0.002})
    assert abs(float(ok["time"][-1]) - 1e-4) < 1e-12
    # a NaN torque from t = 50 µs: FMI 2.0 ends the result there, FMI 3.0 raises
    inp = np.array([(0.0, 100.0, -258.4), (5e-5, 100.0, -258.4), (5e-5, math.nan, -258.4), (1e-4, math.nan, -258.4)],
                   dtype=[("time", float), ("tau_in", float), ("tau_out", float)])
    r = simulate_fmu(str(fmu2), stop_time=1e-4, output_interval=1e-5, input=inp)
    assert abs(float(r["time"][-1]) - 5e-5) < 1e-12 and np.all(np.isfinite(r["omega_in"]))
    with pytest.raises(FMICallException):
        simulate_fmu(str(fmu3), stop_time=1e-4, output_interval=1e-5, input=inp)
