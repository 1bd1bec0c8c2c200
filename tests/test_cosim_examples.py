"""The co-simulation examples run: examples/gear_alone.sh (fmpy simulate + input CSV),
examples/cosim_master.py (scripted master on fmpy's low-level API) and examples/cosim_libcosim.py
(libcosimpy), with physical checks on what they write; step rejection by rollback in the master."""
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import load_module

from fracgear import GearTrain

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
ENV = {**os.environ, **{v: os.environ.get(v, "1") for v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}}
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
    assert d["omega_in"][-1] < 150.0 and d["omega_in"][-1] / d["omega_out"][-1] == pytest.approx(TRAIN.ratios[2], rel=2e-3)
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
    out = run([sys.executable, str(EXAMPLES / "cosim_libcosim.py"), "--system", str(fmu_folder / "OspSystemStructure.xml"),
               "--out", str(tmp_path), "--stop", "0.025", "--settle", "0.02", "--compare-fmpy"], cwd=tmp_path)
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
