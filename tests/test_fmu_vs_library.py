"""The GearTransmission Python FMUs give the library's numbers (`fracgear.simulate`, the steppers),
run the ways a user runs them: fmpy (high- and low-level), the plain `fmpy simulate` command line
with an input file, libcosim (direct and SSP), both FMUs in one process.

The mesh nonlinearity through both FMUs:
- defaults: the FMU equals the library's memory solver bit for bit, the mesh outputs included, and
  the mesh outputs agree with closed forms computed here (mesh frequency, static mesh force);
- a stiffness wave (stiffness_ratio_1 = 1.5) at a steady speed: the largest line of F_mesh_1's
  spectrum is at the reported mesh frequency;
- backlash (backlash_1 = 20 µm) under a reversing torque: contact_1 runs through 1, 0 and -1, the
  tooth force is 0 while separated and never pulls, and the rigid-body momentum equals the impulse;
- invalid mesh settings exit with status 1 and the library's message naming parameter, value and range;
- an FMU state taken in the middle of a nonlinear-mesh run restores exactly (fmpy's FMU2Slave /
  FMU3Slave through fracgear.tooling.fmpy_driver).
"""
import math
import os
import subprocess
import sys
from pathlib import Path

import fmu_runs
import numpy as np
import pytest

from fracgear import GearTrain, simulate
from fracgear.solvers.base import ENERGY_OUTPUT_NAMES, MESH_OUTPUT_NAMES, OUTPUT_NAMES

ROOT = Path(__file__).resolve().parents[1]
FMPY = Path(sys.executable).with_name("fmpy")      # the `fmpy` command of this environment
OUTPUTS = OUTPUT_NAMES + MESH_OUTPUT_NAMES + ENERGY_OUTPUT_NAMES   # every output, in index order
H = 2.0 ** -17          # ≈ 7.6 µs: binary-exact, so fmpy's time grid gives exactly this step every time
N = 128                 # t_end = 2**-10 s ≈ 0.98 ms

# subprocesses: one BLAS thread, for bit-identical comparisons (the solver's ~150x150 matrices gain
# nothing from threads, and the event search's many small matrix exponentials are slow with threads
# on a busy machine)
ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def reference(res):
    return np.column_stack([res.theta, res.omega, res.delta, res.force, res.contact, res.mesh_frequency,
                            res.dynamic_factor, res.heat_flow, res.energy_dissipated, res.energy_stored])


def rel_err(a, b):
    """Largest error of each output column relative to that column's largest magnitude; the energy
    outputs of a row of every output relative to the energy stored (J, and J per second for heat_flow:
    energy_dissipated is a difference of work and stored energy, exact to the rounding of those). NaN in
    both, as the energy outputs of the modal and reference solvers: no error; NaN in one: inf."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    both = np.isnan(a) & np.isnan(b)
    diff = np.where(both, 0.0, np.abs(a - b))
    diff[np.isnan(diff)] = np.inf
    scale = np.max(np.where(np.isnan(b), 0.0, np.abs(b)), axis=0)
    if b.shape[1] == len(OUTPUTS):
        scale[-3:] = np.maximum(scale[-3:], scale[-1])
    scale[scale == 0] = 1.0
    return float(np.max(np.max(diff, axis=0) / scale))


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
                    theta0=theta0, omega0=omega0, quasi_static=qs, energy=True)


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
    assert np.array_equal(r["time"], np.arange(N + 1) * H, equal_nan=True)
    t = np.arange(N + 1) * H
    tau_in = np.where(t >= t_event, 100.0, 0.0)
    res = simulate(GearTrain(J_4=0.02), N * H, H, tau_in=tau_in, tau_out=-2.584 * tau_in, omega0=(10.0, 0, 0),
                   energy=True)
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
        lib.append(st.outputs.tolist() + st.mesh_outputs() + st.energy())
    assert rel_err(var, np.array(lib)) <= 1e-10


def test_fmpy_command_line_with_input_file_and_start_values(fmu2, tmp_path):
    """`fmpy simulate X.fmu --input-file in.csv --start-values ...`: the plain fmpy command."""
    t_event = 2.0 ** -12
    inp = tmp_path / "in.csv"
    inp.write_text('"time","tau_in","tau_mid","tau_out"\n'
                   f"0,0,0,0\n{t_event!r},0,0,0\n{t_event!r},100,0,-258.4\n1,100,0,-258.4\n")
    out = tmp_path / "out.csv"
    cmd = [str(FMPY), "simulate", str(fmu2), "--input-file", str(inp), "--output-file", str(out),
           "--stop-time", repr(N * H), "--output-interval", repr(H),
           "--start-values", "J_4", "0.02", "solver", "memory", "--output-variables", *OUTPUTS]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=tmp_path,
                          env=ENV)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    data = np.genfromtxt(out, delimiter=",", names=True)
    t = np.arange(N + 1) * H
    np.testing.assert_allclose(data["time"], t, rtol=0, atol=1e-15)
    tau_in = np.where(t >= t_event, 100.0, 0.0)
    res = simulate(GearTrain(J_4=0.02), N * H, H, tau_in=tau_in, tau_out=-2.584 * tau_in, energy=True)
    assert rel_err(np.column_stack([data[n] for n in OUTPUTS]), reference(res)) <= 1e-10


def test_fresh_process_uses_the_bundled_package(fmu_path):
    """In a process that has not imported fracgear, the FMU runs the copy in its resources/ (under its
    private name: fracgear itself stays unimported)."""
    r = fmu_runs.run("bundled", fmu_path, 8 * H)
    assert Path(r["fracgear"]).parent.parent.name == "resources" and not r["imported_fracgear"]
    assert not Path(r["fracgear"]).is_relative_to(ROOT)
    ref = simulate(GearTrain(), 8 * H, H, tau_in=100.0, tau_out=-542.4).force[-1, 0]
    assert r["F_mesh_1"] == pytest.approx(ref, rel=1e-12)


def test_both_fmus_in_one_process(fmu2, fmu3, open_fmu):
    """FMI 2.0 and FMI 3.0 instances side by side give identical results (no module collision)."""
    a, b = open_fmu(fmu2, name="a"), open_fmu(fmu3, name="b")
    a.initialize(tau_in=100.0, tau_out=-300.0)
    b.initialize(tau_in=100.0, tau_out=-300.0)
    for _ in range(20):
        assert np.array_equal(a.step(1e-5), b.step(1e-5), equal_nan=True)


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
    res = simulate(GearTrain(J_4=0.02), 1e-3, 1e-5, tau_in=100.0, tau_out=-258.4, energy=True)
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
    res = simulate(GearTrain(J_4=0.02, z_1=50), 5e-4, 1e-5, tau_in=100.0, tau_out=-258.4, solver="modal", energy=True)
    assert rel_err(got[None, :], reference(res)[-1:, :len(OUTPUT_NAMES)]) <= 1e-10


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
    res = simulate(train, 5e-5, 1e-5, tau_in=200.0, tau_out=-200.0 * ratio, quasi_static=True, energy=True)
    assert rel_err(g.run([1e-5] * 5), reference(res)[1:]) <= 1e-10


# === the mesh nonlinearity =========================================================================
# Table 1, written out here for the closed forms below
J = np.array([0.001837, 0.003837 + 0.000071, 0.01740])            # kg m²: pinion, intermediate, output
Z1, Z3 = 51, 19
R = np.array([1.405e-3 * 51, 1.405e-3 * 72, 2.2175e-3 * 19, 2.2175e-3 * 73]) * math.cos(math.radians(20)) / 2
U0 = np.array([1.0, R[0] / R[1], R[0] * R[2] / (R[1] * R[3])])    # rigid rotation referred to the pinion


def static_forces(tau):
    """Quasi-static mesh forces (N) of torques tau (rows): the train accelerates rigidly at
    a = U0·tau / U0·J·U0; the pinion's equation gives F_1, the output gear's F_2."""
    tau = np.atleast_2d(tau)
    a = tau @ U0 / (U0 @ (J * U0))
    return np.column_stack([(tau[:, 0] - J[0] * a) / R[0], (J[2] * U0[2] * a - tau[:, 2]) / R[3]])


def fmpy_simulate(fmu, tmp_path, *args, name="out.csv"):
    """Plain `fmpy simulate` in a subprocess: (process, structured array of the CSV or None)."""
    out = tmp_path / name
    proc = subprocess.run([str(FMPY), "simulate", str(fmu), *map(str, args), "--output-file", str(out)],
                          capture_output=True, text=True, timeout=600, cwd=tmp_path, env=ENV)
    data = np.genfromtxt(out, delimiter=",", names=True) if out.exists() else None
    return proc, data


def write_input(path, rows):
    """An fmpy input CSV: rows of (time, tau_in, tau_mid, tau_out); a repeated time is a step."""
    path.write_text("time,tau_in,tau_mid,tau_out\n" + "".join(",".join(map(repr, r)) + "\n" for r in rows))
    return path


# --- the mesh nonlinearity: defaults bit for bit, plus the mesh outputs --------------------------------
# The torques switch on after 32 steps and reverse after 64. fmpy interpolates the input file
# linearly, w0·v0 + (1 − w0)·v1, which reproduces a constant exactly only when the weights are
# dyadic: binary-exact times and segments of power-of-two length.
T_ON, T_REV = 2.0 ** -12, 2.0 ** -11


def test_defaults_equal_the_library_bit_for_bit(fmu_path, tmp_path):
    """Every new parameter at its default: the 16 outputs of `fmpy simulate` other than the energy outputs
    equal the library's memory-solver run exactly, the energy outputs to 1e-12 of their scale; mesh
    frequency, dynamic factor and contact state agree with the closed forms (z·|ω|/2π, F / F_static, the
    sign of F) to rounding."""
    inp = write_input(tmp_path / "in.csv", [(0.0, 0.0, 0.0, 0.0), (T_ON, 0.0, 0.0, 0.0), (T_ON, 100.0, 0.0, -200.0),
                                            (T_REV, 100.0, 0.0, -200.0), (T_REV, -100.0, 0.0, 200.0),
                                            (2 * T_REV, -100.0, 0.0, 200.0)])
    proc, d = fmpy_simulate(fmu_path, tmp_path, "--input-file", inp, "--stop-time", N * H, "--output-interval", H)
    assert proc.returncode == 0, proc.stderr[-3000:]
    t = np.arange(N + 1) * H
    assert np.array_equal(d["time"], t, equal_nan=True)
    tau_in = np.select([t < T_ON, t < T_REV], [0.0, 100.0], -100.0)
    res = simulate(GearTrain(), N * H, H, tau_in=tau_in, tau_out=-2.0 * tau_in, energy=True)
    lib = dict(zip(OUTPUTS, reference(res).T))
    for name in OUTPUT_NAMES + MESH_OUTPUT_NAMES:
        assert np.array_equal(d[name], lib[name], equal_nan=True), name
    # the energy outputs: the FMU's per step, simulate's from the rows of a block (other summation orders),
    # within 1e-12 of the peak heat flow and of the peak energy stored
    for name in ENERGY_OUTPUT_NAMES:
        scale = np.abs(lib["heat_flow" if name == "heat_flow" else "energy_stored"]).max()
        assert np.abs(d[name] - lib[name]).max() <= 1e-12 * scale, name

    # the mesh outputs against closed forms (the torques of the step just taken; row 0: those at t = 0)
    assert np.allclose(d["mesh_frequency_1"], Z1 * np.abs(d["omega_in"]) / (2 * math.pi), rtol=1e-14, atol=0)
    assert np.allclose(d["mesh_frequency_2"], Z3 * np.abs(d["omega_mid"]) / (2 * math.pi), rtol=1e-14, atol=0)
    held = np.column_stack([np.r_[tau_in[0], tau_in[:-1]], np.zeros(N + 1), -2.0 * np.r_[tau_in[0], tau_in[:-1]]])
    static = static_forces(held)
    loaded = held[:, 0] != 0
    assert np.array_equal(d["dynamic_factor_1"][~loaded], np.zeros((~loaded).sum()), equal_nan=True)
    for i in (1, 2):
        np.testing.assert_allclose(d[f"dynamic_factor_{i}"][loaded], d[f"F_mesh_{i}"][loaded] / static[loaded, i - 1],
                                   rtol=1e-12, atol=0)
        assert np.array_equal(d[f"contact_{i}"], np.where(d[f"F_mesh_{i}"] >= 0, 1, -1), equal_nan=True)
    assert set(d["contact_1"]) == set(d["contact_2"]) == {1, -1}     # the reversal loads the back flanks


# --- a stiffness wave at a steady speed ----------------------------------------------------------------------
def test_stiffness_wave_line_at_the_mesh_frequency(fmu_path, tmp_path):
    """stiffness_ratio_1 = 1.5 (contact ratio 1.7), balanced torques, a steady rigid rotation at
    1500 rad/s: the largest non-DC line of F_mesh_1 is at mesh_frequency_1 = 51·1500/2π = 12.18 kHz,
    within the FFT's resolution. The speed puts the mesh frequency above both natural frequencies
    (5.6 and 10.5 kHz): at lower speeds the harmonic of the wave nearest a resonance is the larger
    line (the quasi-static tooth force does not depend on the stiffness)."""
    omega, tau_in, h, t_end = 1500.0, 100.0, 1e-5, 0.01
    start = {"stiffness_ratio_1": 1.5, "omega_in_0": omega, "omega_mid_0": omega * U0[1],
             "omega_out_0": omega * U0[2], "tau_in": tau_in, "tau_out": -tau_in / U0[2], "start_quasi_static": "true"}
    args = [x for kv in start.items() for x in kv]
    proc, d = fmpy_simulate(fmu_path, tmp_path, "--start-values", *args, "--stop-time", t_end, "--output-interval", h)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert len(d) == round(t_end / h) + 1
    f_mesh = d["mesh_frequency_1"]
    np.testing.assert_allclose(f_mesh, Z1 * np.abs(d["omega_in"]) / (2 * math.pi), rtol=1e-14)
    assert np.ptp(f_mesh) < 0.01 * f_mesh.mean()                       # the speed stays steady
    np.testing.assert_allclose(d["dynamic_factor_1"], d["F_mesh_1"] / (tau_in / R[0]), rtol=1e-12)
    force = d["F_mesh_1"][100:]                                        # after the first millisecond
    spectrum = np.abs(np.fft.rfft((force - force.mean()) * np.hanning(len(force))))
    freq = np.fft.rfftfreq(len(force), h)
    peak = freq[1 + np.argmax(spectrum[1:])]
    assert abs(peak - f_mesh.mean()) <= freq[1], (peak, f_mesh.mean(), freq[1])
    assert set(d["contact_1"]) == {1}                                  # no backlash: the front flanks, F > 0


# --- backlash and a reversing torque ---------------------------------------------------------------------------
def test_backlash_contact_states_under_a_reversing_torque(fmu_path, tmp_path):
    """backlash_1 = 20 µm, the train driven from rest and the torques reversed at 0.4 ms: contact_1
    takes 1, 0 and -1; F_mesh_1 is exactly 0 while contact_1 is 0 and never pulls (>= 0 on the front
    flank, <= 0 on the back); the flanks touch only beyond the half clearance; mesh 2 (no backlash)
    stays closed; and the tooth forces, internal, leave the rigid-body momentum equal to the impulse."""
    b, h, t_end, t_rev, tau = 20e-6, 1e-5, 6e-4, 4e-4, (100.0, -258.4)
    inp = write_input(tmp_path / "reverse.csv", [(0.0, tau[0], 0.0, tau[1]), (t_rev, tau[0], 0.0, tau[1]),
                                                 (t_rev, -tau[0], 0.0, -tau[1]), (1.0, -tau[0], 0.0, -tau[1])])
    proc, d = fmpy_simulate(fmu_path, tmp_path, "--input-file", inp, "--start-values", "backlash_1", b,
                            "--stop-time", t_end, "--output-interval", h)
    assert proc.returncode == 0, proc.stderr[-3000:]
    c, force, delta = d["contact_1"], d["F_mesh_1"], d["delta_1"]
    assert set(c) == {1, 0, -1}
    assert np.array_equal(force[c == 0], np.zeros((c == 0).sum()), equal_nan=True)
    assert (force[c == 1] >= 0).all() and (force[c == -1] <= 0).all() and (force[c != 0] != 0).all()
    assert (delta[c == 1] > b / 2).all() and (delta[c == -1] < -b / 2).all()
    assert (c[np.abs(delta) < b / 2] == 0).all()
    assert set(d["contact_2"]) <= {1, -1}
    # rigid-body angular momentum referred to the pinion = impulse of the torques (U0·tau, held per step)
    momentum = (J * U0) @ np.vstack([d["omega_in"], d["omega_mid"], d["omega_out"]])
    net = (tau[0] * U0[0] + tau[1] * U0[2]) * np.where(d["time"] <= t_rev + 1e-12, d["time"], 2 * t_rev - d["time"])
    assert np.max(np.abs(momentum - net)) <= 1e-12 * np.max(np.abs(net))


# --- invalid settings ----------------------------------------------------------------------------------------
INVALID = [   # (start values, words the printed message must contain)
    (["backlash_1", "-1"], ["backlash_1 = -1.0", "valid range [0, 0.001] m"]),
    (["contact_ratio_1", "3"], ["contact_ratio_1 = 3.0", "valid range [1, 2]"]),
    (["steps_per_mesh_cycle", "0"], ["steps_per_mesh_cycle = 0", "valid range integer in [1, 4096]"]),
    (["event_tolerance", "0"], ["event_tolerance = 0.0", "valid range [1e-15, 0.001] s"]),
    (["solver", "modal", "backlash_1", "1e-5"], ["solver = 'modal' supports only the lossless linear mesh",
                                                 "backlash_1 = 1e-05", "solver = 'memory'"]),
]


@pytest.mark.parametrize("start, words", INVALID, ids=lambda x: "-".join(x) if isinstance(x[0], str) else "")
def test_invalid_mesh_settings_exit_1_with_the_reason(fmu_path, tmp_path, start, words):
    proc, d = fmpy_simulate(fmu_path, tmp_path, "--start-values", *start)
    assert proc.returncode == 1, (proc.returncode, proc.stdout[-2000:], proc.stderr[-2000:])
    lines = [x for x in (proc.stdout + proc.stderr).splitlines() if "invalid parameters:" in x]
    assert lines and all(w in lines[0] for w in words), proc.stdout[-2000:] + proc.stderr[-2000:]
    assert d is None                                  # no result file that looks like a simulation


# --- FMU state of a nonlinear-mesh run --------------------------------------------------------------------------
@pytest.fixture
def one_blas_thread():
    """The Python FMUs run in this process: one BLAS thread, as for the `fmpy simulate` runs (ENV)."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1, user_api="blas"):
        yield


def test_fmu_state_restores_a_nonlinear_mesh_run(fmu_path, open_fmu, one_blas_thread):
    """Backlash and a stiffness wave (the ContactStepper), 12 steps, getFMUstate, 14 more steps; then
    setFMUstate in the same instance, and the serialised state in a fresh instance: both continue
    with exactly the same outputs (contact states included, each read with its own getter)."""
    start = {"backlash_1": 20e-6, "stiffness_ratio_1": 1.5, "mesh_phase_1": 0.3, "event_tolerance": 1e-7,
             "steps_per_mesh_cycle": 16, "tau_in": 100.0, "tau_out": -258.4}
    h, k0, n = 1e-5, 12, 14

    def values(g):
        return [g.get(name) for name in OUTPUTS]

    def run(g):
        rows = []
        for _ in range(n):
            g.step(h)
            rows.append(values(g))
        return np.array(rows)

    g = open_fmu(fmu_path).initialize(**start)
    for _ in range(k0):
        g.step(h)
    saved = values(g)
    state = g.state()
    data = g.serialize(state)
    first = run(g)
    assert len(set(first[:, OUTPUTS.index("contact_1")])) >= 2   # the contact of mesh 1 changes after the saved point
    g.restore(state, time=k0 * h)
    assert values(g) == saved                             # read at once, the Integer outputs too
    again = run(g)
    fresh = open_fmu(fmu_path).initialize(**start)
    fresh.restore(fresh.deserialize(data), time=k0 * h)
    assert values(fresh) == saved
    restored = run(fresh)
    assert np.array_equal(again, first, equal_nan=True) and np.array_equal(restored, first, equal_nan=True)
    assert not [m for m in g.messages + fresh.messages if m[0] > 1], g.messages + fresh.messages
