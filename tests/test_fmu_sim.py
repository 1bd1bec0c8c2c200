"""GearTransmission FMUs against fracgear.simulate: fmpy (high- and low-level), the fmpy command
line with an input file, libcosim (direct and SSP), both FMUs in one process, and the demo."""
import os
import subprocess
import sys
from pathlib import Path

import fmu_runs
import numpy as np
import pytest

from fracgear import GearTrain, simulate
from fracgear.solvers.base import MESH_OUTPUT_NAMES, OUTPUT_NAMES

ROOT = Path(__file__).resolve().parents[1]
OUTPUTS = OUTPUT_NAMES + MESH_OUTPUT_NAMES   # every output, the mesh outputs (issue 13) last
H = 2.0 ** -17          # ≈ 7.6 µs: binary-exact, so fmpy's time grid gives exactly this step every time
N = 128                 # t_end = 2**-10 s ≈ 0.98 ms


# subprocesses: BLAS on one thread (the solver's ~150x150 matrices gain nothing from threads)
SUBPROCESS_ENV = {**os.environ, **{v: os.environ.get(v, "1") for v in
                                   ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}}


def reference(res):
    return np.column_stack([res.theta, res.omega, res.delta, res.force, res.contact, res.mesh_frequency,
                            res.dynamic_factor])


def rel_err(a, b):
    """Largest error of each output column relative to that column's largest magnitude."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    scale = np.max(np.abs(b), axis=0)
    scale[scale == 0] = 1.0
    return float(np.max(np.max(np.abs(a - b), axis=0) / scale))


CASES = {
    "memory": dict(params={"J_1": 0.002, "c_alpha_2": 4e6, "alpha_2": 0.6, "tolerance": 1e-8,
                           "theta_in_0": 0.3, "omega_in_0": 50.0, "omega_mid_0": 50.0 * 51 / 72,
                           "omega_out_0": 50.0 * 51 / 72 * 19 / 73, "start_quasi_static": True},
                   tau=(100.0, 0.0, -258.4)),
    "modal": dict(params={"solver": "modal"}, tau=(100.0, 5.0, -542.4)),
    "reference": dict(params={"solver": "reference", "alpha_1": 0.3, "alpha_2": 0.7}, tau=(-80.0, 0.0, 200.0)),
}


def library_run(case, t_end, step):
    p = dict(case["params"])
    solver = p.pop("solver", "memory")
    tol = p.pop("tolerance", 1e-6)
    theta0 = tuple(p.pop(f"theta_{k}_0", 0.0) for k in ("in", "mid", "out"))
    omega0 = tuple(p.pop(f"omega_{k}_0", 0.0) for k in ("in", "mid", "out"))
    qs = p.pop("start_quasi_static", False)
    return simulate(GearTrain(**p), t_end, step, *case["tau"], solver=solver, tolerance=tol,
                    theta0=theta0, omega0=omega0, quasi_static=qs)


@pytest.mark.parametrize("solver", sorted(CASES))
def test_low_level_matches_library(fmu_path, open_fmu, solver):
    """fmpy's FMU2Slave / FMU3Slave, constant torques, non-default settings: equal to fracgear.simulate."""
    case = CASES[solver]
    g = open_fmu(fmu_path)
    g.initialize(**case["params"], **dict(zip(("tau_in", "tau_mid", "tau_out"), case["tau"])))
    out = np.vstack([g.outputs(), g.run([1e-5] * 60)])
    ref = reference(library_run(case, 60e-5, 1e-5))
    assert rel_err(out, ref) <= 1e-10
    assert not [m for m in g.messages if m[0] > 1], g.messages


def torque_step_input(t_event):
    dtype = [("time", float), ("tau_in", float), ("tau_mid", float), ("tau_out", float)]
    return np.array([(0.0, 0.0, 0.0, 0.0), (t_event, 0.0, 0.0, 0.0), (t_event, 100.0, 0.0, -258.4),
                     (1.0, 100.0, 0.0, -258.4)], dtype=dtype)


def test_fmpy_simulate_with_input_matches_library(fmu_path):
    """High-level fmpy.simulate_fmu with a torque step input and start values."""
    from fmpy import simulate_fmu

    t_event = 2.0 ** -12
    r = simulate_fmu(str(fmu_path), stop_time=N * H, output_interval=H, input=torque_step_input(t_event),
                     start_values={"J_4": 0.02, "omega_in_0": 10.0}, output=list(OUTPUTS))
    assert np.array_equal(r["time"], np.arange(N + 1) * H)
    t = np.arange(N + 1) * H
    tau_in = np.where(t >= t_event, 100.0, 0.0)
    res = simulate(GearTrain(J_4=0.02), N * H, H, tau_in=tau_in, tau_out=-2.584 * tau_in, omega0=(10.0, 0, 0))
    out = np.column_stack([r[n] for n in OUTPUTS])
    assert rel_err(out, reference(res)) <= 1e-10


def test_results_do_not_depend_on_the_communication_steps(fmu2, open_fmu):
    """1e-4 s vs 1e-6 s vs variable steps agree at common points to 1e-8 (torque change at 0.5 ms)."""
    def run(steps):
        g = open_fmu(fmu2)
        g.initialize(tau_in=100.0, tau_out=-258.4)
        t, rows, times = 0.0, [], []
        for h in steps:
            if abs(t - 5e-4) < 1e-12:
                g.set(tau_in=50.0, tau_mid=3.0)
            rows.append(g.step(h))
            t += h
            times.append(t)
        return np.array(times), np.array(rows)

    t4, coarse = run([1e-4] * 10)
    t6, fine = run([1e-6] * 1000)
    pattern = [1e-5, 3e-5, 2e-5, 4e-5]
    tv, var = run(pattern * 10)
    fine_at = fine[99::100]
    var_at = var[len(pattern) - 1::len(pattern)]
    np.testing.assert_allclose(t6[99::100], t4, rtol=1e-12)
    np.testing.assert_allclose(tv[len(pattern) - 1::len(pattern)], t4, rtol=1e-12)
    assert rel_err(fine_at, coarse) <= 1e-8
    assert rel_err(var_at, coarse) <= 1e-8
    # the variable-step run is the library stepped with the same steps
    from fracgear import make_stepper
    st = make_stepper(GearTrain())
    tau = np.array([100.0, 0.0, -258.4])
    lib, t = [], 0.0
    for h in pattern * 10:
        if abs(t - 5e-4) < 1e-12:
            tau = np.array([50.0, 3.0, -258.4])
        st.step(h, tau)
        t += h
        lib.append(st.outputs.tolist() + st.mesh_outputs())
    assert rel_err(var, np.array(lib)) <= 1e-10


def test_fmpy_command_line_with_input_file_and_start_values(fmu2, tmp_path):
    """`fmpy simulate X.fmu --input-file in.csv --start-values ...`: the plain fmpy command."""
    t_event = 2.0 ** -12
    inp = tmp_path / "in.csv"
    inp.write_text('"time","tau_in","tau_mid","tau_out"\n'
                   f"0,0,0,0\n{t_event!r},0,0,0\n{t_event!r},100,0,-258.4\n1,100,0,-258.4\n")
    out = tmp_path / "out.csv"
    cmd = [str(Path(sys.executable).with_name("fmpy")), "simulate", str(fmu2), "--input-file", str(inp), "--output-file", str(out),
           "--stop-time", repr(N * H), "--output-interval", repr(H), "--start-values", "J_4", "0.02", "solver", "memory",
           "--output-variables", *OUTPUTS]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=tmp_path,
                          env=SUBPROCESS_ENV)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    data = np.genfromtxt(out, delimiter=",", names=True)
    t = np.arange(N + 1) * H
    np.testing.assert_allclose(data["time"], t, rtol=0, atol=1e-15)
    tau_in = np.where(t >= t_event, 100.0, 0.0)
    res = simulate(GearTrain(J_4=0.02), N * H, H, tau_in=tau_in, tau_out=-2.584 * tau_in)
    assert rel_err(np.column_stack([data[n] for n in OUTPUTS]), reference(res)) <= 1e-10


def test_fresh_process_uses_the_bundled_package(fmu_path):
    """In a process that has not imported fracgear, the FMU runs the copy in its resources/."""
    r = fmu_runs.run("bundled", fmu_path, 8 * H)
    assert Path(r["fracgear"]).parent.parent.name == "resources"
    assert not Path(r["fracgear"]).is_relative_to(ROOT)
    ref = simulate(GearTrain(), 8 * H, H, tau_in=100.0, tau_out=-542.4).force[-1, 0]
    assert r["F_mesh_1"] == pytest.approx(ref, rel=1e-12)


def test_both_fmus_in_one_process(fmu2, fmu3, open_fmu):
    """FMI 2.0 and FMI 3.0 instances side by side give identical results (no module collision)."""
    a, b = open_fmu(fmu2, name="a"), open_fmu(fmu3, name="b")
    a.initialize(tau_in=100.0, tau_out=-300.0)
    b.initialize(tau_in=100.0, tau_out=-300.0)
    for _ in range(20):
        assert np.array_equal(a.step(1e-5), b.step(1e-5))


def _cosim_vars(ex, idx):
    return {v.name.decode(): v.reference for v in ex.slave_variables(idx)}


def test_libcosim_matches_library(fmu2):
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_step_size(step_size=10_000)   # ns
    idx = ex.add_local_slave(CosimLocalSlave(fmu_path=str(fmu2), instance_name="gear"))
    v = _cosim_vars(ex, idx)
    ex.real_initial_value(idx, v["J_4"], 0.02)
    ex.real_initial_value(idx, v["tau_in"], 100.0)
    ex.real_initial_value(idx, v["tau_out"], -258.4)
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    assert ex.step(step_count=100)
    got = np.array(obs.last_real_values(idx, [v[n] for n in OUTPUT_NAMES]))
    res = simulate(GearTrain(J_4=0.02), 1e-3, 1e-5, tau_in=100.0, tau_out=-258.4)
    assert rel_err(got[None, :], reference(res)[-1:, :len(OUTPUT_NAMES)]) <= 1e-10


SSD = """<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
    xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
    xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"
    version="1.0" name="gearbox">
  <ssd:System name="drive">
    <ssd:Elements>
      <ssd:Component name="gear" source="resources/GearTransmission.fmu">
        <ssd:ParameterBindings>
          <ssd:ParameterBinding>
            <ssd:ParameterValues>
              <ssv:ParameterSet version="1.0" name="gear-parameters">
                <ssv:Parameters>
                  <ssv:Parameter name="J_4"><ssv:Real value="0.02"/></ssv:Parameter>
                  <ssv:Parameter name="tau_in"><ssv:Real value="100"/></ssv:Parameter>
                  <ssv:Parameter name="tau_out"><ssv:Real value="-258.4"/></ssv:Parameter>
                  <ssv:Parameter name="solver"><ssv:String value="modal"/></ssv:Parameter>
                  <ssv:Parameter name="z_1"><ssv:Integer value="50"/></ssv:Parameter>
                </ssv:Parameters>
              </ssv:ParameterSet>
            </ssd:ParameterValues>
          </ssd:ParameterBinding>
        </ssd:ParameterBindings>
      </ssd:Component>
    </ssd:Elements>
  </ssd:System>
</ssd:SystemStructureDescription>
"""


def test_libcosim_runs_an_ssp_with_parameter_bindings(fmu2, tmp_path):
    """The SSP import described in docs/fmu.md: one component, ParameterBindings, libcosim."""
    import zipfile

    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    ssp = tmp_path / "gearbox.ssp"
    with zipfile.ZipFile(ssp, "w") as z:
        z.writestr("SystemStructure.ssd", SSD)
        z.write(fmu2, "resources/GearTransmission.fmu")
    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_ssp_file(str(ssp), step_size=10_000)
    idx = ex.slave_index_from_instance_name("gear")
    v = _cosim_vars(ex, idx)
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    assert ex.step(step_count=50)
    got = np.array(obs.last_real_values(idx, [v[n] for n in OUTPUT_NAMES]))
    res = simulate(GearTrain(J_4=0.02, z_1=50), 5e-4, 1e-5, tau_in=100.0, tau_out=-258.4, solver="modal")
    assert rel_err(got[None, :], reference(res)[-1:, :len(OUTPUT_NAMES)]) <= 1e-10


@pytest.mark.slow
def test_demo_script(fmu2, tmp_path):
    """examples/demo.py (what `make demo` runs): fmpy simulate with the input file, summary, PNG."""
    proc = subprocess.run([sys.executable, str(ROOT / "examples" / "demo.py"), "--fmu", str(fmu2),
                           "--out", str(tmp_path)], capture_output=True, text=True, timeout=600, cwd=tmp_path,
                          env=SUBPROCESS_ENV)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    text = proc.stdout
    for word in ("final speeds", "omega_in", "F_mesh_1", "F_mesh_2", "delta_1", "delta_2", "rpm"):
        assert word in text
    png = tmp_path / "demo.png"
    assert png.exists() and png.stat().st_size > 10_000
    data = np.genfromtxt(tmp_path / "demo_result.csv", delimiter=",", names=True)
    assert data["time"][-1] == pytest.approx(0.01)
    assert np.all(np.isfinite([data[n] for n in OUTPUT_NAMES]))


def test_fmi3_time_variable_follows_the_steps(fmu3, open_fmu):
    """`time` is the current communication point (pythonfmu3 does not pass the start time to
    the slave, so it is known from the first doStep on)."""
    g = open_fmu(fmu3)
    g.initialize(start_time=0.25)
    g.run([1e-5, 2e-5])
    assert g.get("time") == 0.25 + 1e-5 + 2e-5


def test_outputs_in_initialisation_mode_follow_the_inputs(fmu_path, open_fmu):
    """Quasi-static start: outputs read during initialisation reflect the current torques."""
    g = open_fmu(fmu_path)
    f = g.fmu
    if g.fmi3:
        f.enterInitializationMode(startTime=0.0)
    else:
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
    train = GearTrain()
    r, ratio = train.base_radii, train.ratios[2]
    g.set(start_quasi_static=True, tau_in=100.0, tau_out=-100.0 * ratio)
    f1 = g.get("F_mesh_1")
    g.set(tau_in=200.0, tau_out=-200.0 * ratio)
    f2 = g.get("F_mesh_1")
    f.exitInitializationMode()
    assert f1 == pytest.approx(100.0 / r[0], rel=1e-12)    # balanced: F_1 = tau_in / r_1
    assert f2 == pytest.approx(2 * f1, rel=1e-12)
    assert g.get("F_mesh_1") == f2
    res = simulate(train, 5e-5, 1e-5, tau_in=200.0, tau_out=-200.0 * ratio, quasi_static=True)
    assert rel_err(g.run([1e-5] * 5), reference(res)[1:]) <= 1e-10
