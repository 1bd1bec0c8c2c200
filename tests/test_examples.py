"""The examples run as a user runs them, with checks on what they write: examples/demo.py (what
`make demo` runs), the co-simulation examples examples/gear_alone.sh (fmpy simulate + input CSV),
examples/cosim_master.py (scripted master on fmpy's low-level API, with step rejection by rollback)
and examples/cosim_libcosim.py (libcosimpy), examples/sweep_alpha.py and examples/mesh_resonance.py.
"""
import math
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import load_module

from fracgear import GearTrain
from fracgear.solvers.base import OUTPUT_NAMES

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
ENV = {**os.environ, **{v: os.environ.get(v, "1") for v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS",
                                                               "MKL_NUM_THREADS")}}
TRAIN = GearTrain()


def run(cmd, cwd, timeout=600):
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=cwd, env=ENV)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc.stdout


def read_csv(path):
    data = np.genfromtxt(path, delimiter=",", names=True, deletechars="")
    return {n: data[n] for n in data.dtype.names}


def number(text, pattern):
    m = re.search(pattern, text)
    assert m, (pattern, text)
    return float(m.group(1))


@pytest.fixture
def fmu_folder(fmu_dir, drive_fmu, load_fmu, ssp_file, osp_file):
    return fmu_dir


# --- the demo and the co-simulation examples -------------------------------------------------------
@pytest.mark.slow
def test_demo_script(fmu2, tmp_path):
    """examples/demo.py (what `make demo` runs): fmpy simulate with the input file, summary, PNG."""
    proc = subprocess.run([sys.executable, str(EXAMPLES / "demo.py"), "--fmu", str(fmu2),
                           "--out", str(tmp_path)], capture_output=True, text=True, timeout=600, cwd=tmp_path,
                          env=ENV)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    text = proc.stdout
    for word in ("final speeds", "omega_in", "F_mesh_1", "F_mesh_2", "delta_1", "delta_2", "rpm"):
        assert word in text
    png = tmp_path / "demo.png"
    assert png.exists() and png.stat().st_size > 10_000
    data = np.genfromtxt(tmp_path / "demo_result.csv", delimiter=",", names=True)
    assert data["time"][-1] == pytest.approx(0.01)
    assert np.all(np.isfinite([data[n] for n in OUTPUT_NAMES]))


@pytest.mark.skipif(shutil.which("bash") is None, reason="needs bash")
def test_gear_alone_shell_example(fmu2, tmp_path):
    out = run(["bash", str(EXAMPLES / "gear_alone.sh"), str(fmu2), str(tmp_path)], cwd=tmp_path)
    d = read_csv(tmp_path / "gear_alone.csv")
    t = d["time"]
    assert len(t) == 1001 and t[-1] == pytest.approx(0.01)
    r = TRAIN.base_radii
    before = t < 0.002
    # quasi-static start under balanced torques: the forces stay at torque / base radius
    assert np.abs(d["F_mesh_1"][before] / (90.0 / r[0]) - 1).max() < 1e-9
    assert np.abs(d["F_mesh_2"][before] / (488.1733746 / r[3]) - 1).max() < 1e-8
    assert d["omega_in"][before] == pytest.approx(150.0, rel=1e-9)
    assert d["F_mesh_2"][(t > 0.002) & (t <= 0.004)].max() > 700.0 / r[3]       # the impact rings up
    assert d["omega_in"][-1] < 150.0
    assert d["omega_in"][-1] / d["omega_out"][-1] == pytest.approx(TRAIN.ratios[2], rel=2e-3)
    assert "before the impact" in out and "speeds at the end" in out


def test_cosim_master_example(fmu_folder, tmp_path):
    out = run([sys.executable, str(EXAMPLES / "cosim_master.py"), "--fmu-dir", str(fmu_folder), "--out", str(tmp_path),
               "--stop", "0.03", "--settle", "0.02", "--no-progress"], cwd=tmp_path)
    assert (tmp_path / "cosim_master.png").stat().st_size > 20_000
    d = read_csv(tmp_path / "cosim_master.csv")
    t = d["time"]
    assert len(t) == 3001 and t[-1] == pytest.approx(0.03)
    after = t >= 0.02
    assert np.abs(d["gear.omega_in"][after] / d["gear.omega_out"][after] / TRAIN.ratios[2] - 1).max() <= 2e-3
    assert number(out, r"max \|omega_in/omega_out / [\d.]+ - 1\| = ([\d.e+-]+)") <= 2e-3
    # energy, from the CSV: the inputs of row k act over [t_k, t_k+1]
    w_drive = np.sum(d["gear.tau_in"][:-1] * np.diff(d["gear.theta_in"]))
    w_load = -np.sum(d["gear.tau_out"][:-1] * np.diff(d["gear.theta_out"]))
    J = np.array([TRAIN.J_1, TRAIN.J_2 + TRAIN.J_3, TRAIN.J_4])
    w = np.column_stack([d[f"gear.omega_{k}"] for k in ("in", "mid", "out")])
    d_kin = 0.5 * J @ (w[-1] ** 2 - w[0] ** 2)
    e_mesh = sum(np.sum(0.5 * (d[f"gear.F_mesh_{i}"][1:] + d[f"gear.F_mesh_{i}"][:-1]) * np.diff(d[f"gear.delta_{i}"]))
                 for i in (1, 2))
    residual = w_drive - w_load - d_kin - e_mesh
    assert abs(residual) <= 1e-8 * w_drive and abs(residual) <= 1e-3 * e_mesh, (w_drive, w_load, d_kin, e_mesh)
    # Gauss-Seidel: the machines see the speeds at the end of the step, the gear the torques from the start
    assert np.array_equal(d["drive.omega"], d["gear.omega_in"]) and np.array_equal(d["gear.tau_in"], d["drive.tau"])


def test_cosim_libcosim_example(fmu_folder, tmp_path):
    out = run([sys.executable, str(EXAMPLES / "cosim_libcosim.py"),
               "--system", str(fmu_folder / "OspSystemStructure.xml"), "--out", str(tmp_path),
               "--stop", "0.025", "--settle", "0.02", "--compare-fmpy"], cwd=tmp_path)
    assert (tmp_path / "cosim_libcosim.png").stat().st_size > 20_000
    d = read_csv(tmp_path / "cosim_libcosim.csv")
    assert len(d["time"]) == 2501 and d["time"][-1] == pytest.approx(0.025)
    assert number(out, r"max \|omega_in/omega_out / [\d.]+ - 1\| = ([\d.e+-]+)") <= 2e-3
    assert number(out, r"largest difference at matching steps ([\d.e+-]+)") <= 1e-6
    assert abs(number(out, r"residual ([-\d.e+]+) J")) <= 1e-8 * number(out, r"energy: drive ([\d.e+-]+) J")


# --- the master in process: rollback ------------------------------------------------------------
def load_master():
    return load_module(EXAMPLES / "cosim_master.py", "cosim_master_example")


def test_rollback_without_rejections_changes_nothing(fmu_folder):
    """Saving, freeing (and not restoring) FMU states around every step leaves the run bit for bit."""
    m = load_master()
    names, plain, _ = m.simulate(fmu_folder, scheme="jacobi", step=1e-5, stop=2e-3, progress=False)
    names2, guarded, master = m.simulate(fmu_folder, scheme="jacobi", step=1e-5, stop=2e-3, reject=True,
                                         rtol=1e9, progress=False)
    assert master.rejected == 0 and names == names2
    assert np.array_equal(plain, guarded)


def test_step_rejection_refines_where_the_coupling_changes_fast(fmu_folder):
    """Coarse steps (1e-4 s) with rejection: rolled-back steps are redone as half steps; the result
    at the coarse grid is closer to a fine fixed-step run (1e-5 s) than the coarse run without."""
    m = load_master()
    kw = dict(scheme="gauss-seidel", stop=0.01, progress=False)
    names, fine, _ = m.simulate(fmu_folder, step=1e-5, **kw)
    _, coarse, _ = m.simulate(fmu_folder, step=1e-4, **kw)
    _, adaptive, master = m.simulate(fmu_folder, step=1e-4, reject=True, rtol=0.005, **kw)
    assert master.rejected > 0
    h = adaptive[:, names.index("step")]
    assert h[1:].min() < 1e-4 and np.isclose(h[1:].sum(), 0.01)
    col = names.index("gear.omega_in")

    def at_grid(data):
        t = data[:, 0]
        keep = np.isclose((t / 1e-4) - np.round(t / 1e-4), 0.0, atol=1e-6)
        return t[keep], data[keep, col]

    tf, wf = at_grid(fine)
    tc, wc = at_grid(coarse)
    ta, wa = at_grid(adaptive)
    assert np.allclose(tf, tc) and np.allclose(tf, ta)
    err_coarse, err_adaptive = np.abs(wc - wf).max(), np.abs(wa - wf).max()
    assert err_adaptive < 0.5 * err_coarse, (err_adaptive, err_coarse)


# --- parameter studies -------------------------------------------------------------------------------
def test_sweep_alpha_example(tmp_path):
    """3 values of α = α_1 = α_2 over 5 ms, run serially (`--workers 0`; the Dask paths of the sweep are
    tested in test_sweep.py): the decay time falls with α."""
    example = EXAMPLES / "sweep_alpha.py"
    res = subprocess.run([sys.executable, str(example), "--points", "3", "--t-end", "5e-3", "--workers", "0",
                          "--out", str(tmp_path)], capture_output=True, text=True, env=ENV, timeout=300)
    assert res.returncode == 0, res.stderr
    df = pd.read_csv(tmp_path / "sweep_alpha.csv")
    assert list(df["alpha_1"]) == [0.0, 0.5, 1.0] and list(df["alpha_2"]) == [0.0, 0.5, 1.0]
    # α = 0: elastic teeth, no damping, the start-up ringing never decays; α = 1: viscous, settles at once
    assert math.isnan(df.loc[0, "decay_time"])
    assert 0 < df.loc[2, "decay_time"] < df.loc[1, "decay_time"] < 5e-3
    assert (tmp_path / "sweep_alpha.png").stat().st_size > 10_000


F_FROM, F_TO, RAMP = 9000.0, 12000.0, 0.01    # Hz, Hz, s: the --quick settings


def test_mesh_resonance_example_quick(tmp_path):
    """examples/mesh_resonance.py --quick writes a table that obeys the physics.

    Quick mode: α = 0.3, stage 1 mesh frequency ramped 9 → 12 kHz (and back) in 10 ms after 2 ms held.
    Checked against numbers derived here, not by the example: the mesh cycles of a ramp (z_1·Δθ_in/2π
    of the commanded speed profile), the mesh frequency of each cycle (the speed controller tracks the
    commanded ramp to 1 %), and the force limit (with backlash the tooth force never pulls: dynamic
    factor ≥ 0, while the two-sided linear mesh does pull near the resonance).
    """
    res = subprocess.run([sys.executable, str(EXAMPLES / "mesh_resonance.py"), "--quick", "--out", str(tmp_path)],
                         capture_output=True, text=True, env=ENV, timeout=600)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "alpha = 0.3: ramps up and down differ" in res.stdout
    table = pd.read_csv(tmp_path / "mesh_resonance.csv")
    assert set(table["alpha"]) == {0.3}
    # a linear ramp of the mesh frequency passes (F_FROM + F_TO)/2·RAMP = 105 mesh cycles; the table
    # drops the first and the last, which the ramp's ends cut
    cycles = (F_FROM + F_TO) / 2 * RAMP - 2
    for (backlash, direction), rows in table.groupby(["backlash_1", "direction"]):
        f = rows["mesh_frequency_1"].to_numpy()
        assert abs(len(rows) - cycles) <= 1.5, (backlash, direction, len(rows))
        start, end = (F_FROM, F_TO) if direction == "up" else (F_TO, F_FROM)
        # the commanded ramp f(t) = start + a·t has rolled N(t) = start·t + a·t²/2 cycles at f = √(start² + 2aN);
        # whole cycle k is centred at N = k + 1 ± 0.5
        a = (end - start) / RAMP
        commanded = np.sqrt(start ** 2 + 2 * a * (np.arange(len(f)) + 1.0))
        assert np.abs(f - commanded).max() <= 0.01 * min(start, end), (backlash, direction)
        if backlash > 0:
            assert rows["least_dynamic_factor_1"].min() >= 0.0         # never pulls
            assert rows["share_not_transmitting"].max() > 0.0         # the teeth do separate
    linear = table[table["backlash_1"] == 0]
    assert set(linear["direction"]) == {"up"}
    assert linear["least_dynamic_factor_1"].min() < 0.0               # the two-sided mesh pulls
    png = tmp_path / "mesh_resonance.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
