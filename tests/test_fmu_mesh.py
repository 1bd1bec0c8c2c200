"""The mesh nonlinearity through both Python FMUs, the way a user runs them: plain `fmpy simulate`
(exit status, CSV), and fmpy's FMU2Slave / FMU3Slave for FMU states.

- defaults: the FMU equals the library's memory solver bit for bit, the new outputs included, and
  the mesh outputs agree with closed forms computed here (mesh frequency, static mesh force);
- a stiffness wave (stiffness_ratio_1 = 1.5) at a steady speed: the largest line of F_mesh_1's
  spectrum is at the reported mesh frequency;
- backlash (backlash_1 = 20 µm) under a reversing torque: contact_1 runs through 1, 0 and -1, the
  tooth force is 0 while separated and never pulls, and the rigid-body momentum equals the impulse;
- invalid mesh settings exit with status 1 and a message naming parameter, value and range;
- an FMU state taken in the middle of a nonlinear-mesh run restores exactly (fmpy's FMU2Slave /
  FMU3Slave through fracgear.tooling.fmpy_driver);
- the modelDescription: the seed's value references unchanged, the new variables after them.
"""
import math
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest

from fracgear import GearTrain, simulate
from fracgear.model.train import MESH_PARAMETERS

FMPY = Path(sys.executable).with_name("fmpy")      # the `fmpy` command of this environment
# one BLAS thread: bit-identical comparisons, and the event search's many small matrix exponentials
# are slow with threads on a busy machine
ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
OUTPUTS = ("theta_in", "theta_mid", "theta_out", "omega_in", "omega_mid", "omega_out", "delta_1", "delta_2",
           "F_mesh_1", "F_mesh_2")
MESH_OUTPUTS = ("contact_1", "contact_2", "mesh_frequency_1", "mesh_frequency_2", "dynamic_factor_1",
                "dynamic_factor_2")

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


# --- defaults: today's results, plus the mesh outputs ---------------------------------------------------
H = 2.0 ** -17          # ≈ 7.6 µs: binary-exact, so every communication step fmpy takes is exactly H
N = 128
# The torques switch on after 32 steps and reverse after 64. fmpy interpolates the input file
# linearly, w0·v0 + (1 − w0)·v1, which reproduces a constant exactly only when the weights are
# dyadic: binary-exact times and segments of power-of-two length.
T_ON, T_REV = 2.0 ** -12, 2.0 ** -11


def test_defaults_equal_the_library_bit_for_bit(fmu_path, tmp_path):
    """Every new parameter at its default: all 16 outputs of `fmpy simulate` equal the library's
    memory-solver run exactly; mesh frequency, dynamic factor and contact state agree with the closed
    forms (z·|ω|/2π, F / F_static, the sign of F) to rounding."""
    inp = write_input(tmp_path / "in.csv", [(0.0, 0.0, 0.0, 0.0), (T_ON, 0.0, 0.0, 0.0), (T_ON, 100.0, 0.0, -200.0),
                                            (T_REV, 100.0, 0.0, -200.0), (T_REV, -100.0, 0.0, 200.0),
                                            (2 * T_REV, -100.0, 0.0, 200.0)])
    proc, d = fmpy_simulate(fmu_path, tmp_path, "--input-file", inp, "--stop-time", N * H, "--output-interval", H)
    assert proc.returncode == 0, proc.stderr[-3000:]
    t = np.arange(N + 1) * H
    assert np.array_equal(d["time"], t)
    tau_in = np.select([t < T_ON, t < T_REV], [0.0, 100.0], -100.0)
    res = simulate(GearTrain(), N * H, H, tau_in=tau_in, tau_out=-2.0 * tau_in)
    lib = dict(zip(OUTPUTS + MESH_OUTPUTS, np.column_stack([res.theta, res.omega, res.delta, res.force, res.contact,
                                                              res.mesh_frequency, res.dynamic_factor]).T))
    for name in OUTPUTS + MESH_OUTPUTS:
        assert np.array_equal(d[name], lib[name]), name

    # the mesh outputs against closed forms (the torques of the step just taken; row 0: those at t = 0)
    assert np.allclose(d["mesh_frequency_1"], Z1 * np.abs(d["omega_in"]) / (2 * math.pi), rtol=1e-14, atol=0)
    assert np.allclose(d["mesh_frequency_2"], Z3 * np.abs(d["omega_mid"]) / (2 * math.pi), rtol=1e-14, atol=0)
    held = np.column_stack([np.r_[tau_in[0], tau_in[:-1]], np.zeros(N + 1), -2.0 * np.r_[tau_in[0], tau_in[:-1]]])
    static = static_forces(held)
    loaded = held[:, 0] != 0
    assert np.array_equal(d["dynamic_factor_1"][~loaded], np.zeros((~loaded).sum()))
    for i in (1, 2):
        np.testing.assert_allclose(d[f"dynamic_factor_{i}"][loaded], d[f"F_mesh_{i}"][loaded] / static[loaded, i - 1],
                                   rtol=1e-12, atol=0)
        assert np.array_equal(d[f"contact_{i}"], np.where(d[f"F_mesh_{i}"] >= 0, 1, -1))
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
    assert np.array_equal(force[c == 0], np.zeros((c == 0).sum()))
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
    (["solver", "modal", "backlash_1", "1e-5"], ["solver = 'modal' supports only the linear mesh", "backlash_1 = 1e-05",
                                                 "solver = 'memory'"]),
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
        return [g.get(name) for name in OUTPUTS + MESH_OUTPUTS]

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
    assert len(set(first[:, len(OUTPUTS)])) >= 2          # the contact of mesh 1 changes after the saved point
    g.restore(state, time=k0 * h)
    assert values(g) == saved                             # read at once, the Integer outputs too
    again = run(g)
    fresh = open_fmu(fmu_path).initialize(**start)
    fresh.restore(fresh.deserialize(data), time=k0 * h)
    assert values(fresh) == saved
    restored = run(fresh)
    assert np.array_equal(again, first) and np.array_equal(restored, first)
    assert not [m for m in g.messages + fresh.messages if m[0] > 1], g.messages + fresh.messages


# --- modelDescription ------------------------------------------------------------------------------------------
SEED_VARIABLES = (   # the value-reference order of the seed's FMUs (629a11e), unchanged
    "J_1", "J_2", "J_3", "J_4", "z_1", "z_2", "z_3", "z_4", "m_12", "m_34", "pressure_angle", "c_1", "c_2",
    "alpha_1", "alpha_2", "c_alpha_1", "c_alpha_2", "solver", "tolerance", "theta_in_0", "theta_mid_0",
    "theta_out_0", "omega_in_0", "omega_mid_0", "omega_out_0", "start_quasi_static", "tau_in", "tau_mid", "tau_out",
    *OUTPUTS)
MESH_SETTINGS = {"event_tolerance": ("s", 1e-9, 1e-15, 1e-3), "steps_per_mesh_cycle": (None, 32, 1, 4096)}


def test_model_description_keeps_the_seed_layout_and_adds_the_mesh_variables(fmu_path):
    with zipfile.ZipFile(fmu_path) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    fmi3 = root.get("fmiVersion") == "3.0"
    real, integer = ("Float64", "Int32") if fmi3 else ("Real", "Integer")
    variables = {}
    for el in root.find("ModelVariables"):
        t = el if fmi3 else el[0]
        variables[el.get("name")] = (int(el.get("valueReference")), el, t, t.tag)
    offset = 1 if fmi3 else 0                       # FMI 3.0: time at value reference 0
    order = (*SEED_VARIABLES, *MESH_OUTPUTS, *(p.name for p in MESH_PARAMETERS), *MESH_SETTINGS)
    assert [n for n, _ in sorted(variables.items(), key=lambda kv: kv[1][0]) if n != "time"] == list(order)
    assert [variables[n][0] for n in order] == list(range(offset, offset + len(order)))
    for name in MESH_OUTPUTS:
        vr, el, t, tag = variables[name]
        kind = integer if name.startswith("contact") else real
        variability = "discrete" if kind == integer else "continuous"
        assert (tag, el.get("causality"), el.get("variability"), el.get("initial")) == \
            (kind, "output", variability, "calculated"), name
        assert t.get("unit") == {"contact": None, "mesh_frequency": "Hz", "dynamic_factor": "1"}[name.rsplit("_", 1)[0]]
        assert el.get("description"), name
    for p in MESH_PARAMETERS:
        vr, el, t, tag = variables[p.name]
        assert (tag, el.get("causality"), el.get("variability")) == (real, "parameter", "fixed"), p.name
        assert (t.get("unit"), float(t.get("start")), float(t.get("min")), float(t.get("max"))) == \
            (p.unit, p.default, p.minimum, p.maximum), p.name
    for name, (unit, start, lo, hi) in MESH_SETTINGS.items():
        vr, el, t, tag = variables[name]
        assert (tag, t.get("unit"), float(t.get("start")), float(t.get("min")), float(t.get("max"))) == \
            (integer if unit is None else real, unit, start, lo, hi), name
    # the defaults are the seed's linear mesh (Table 1's mesh phasing 0.257 for mesh 2)
    defaults = {n: float(variables[n][2].get("start")) for n in (p.name for p in MESH_PARAMETERS)}
    assert defaults == {"contact_ratio_1": 1.7, "stiffness_ratio_1": 1.0, "mesh_phase_1": 0.0, "backlash_1": 0.0,
                        "ste_amplitude_1": 0.0, "ste_second_1": 0.0, "ste_third_1": 0.0,
                        "contact_ratio_2": 1.7, "stiffness_ratio_2": 1.0, "mesh_phase_2": 0.257, "backlash_2": 0.0,
                        "ste_amplitude_2": 0.0, "ste_second_2": 0.0, "ste_third_2": 0.0}
