"""dist/DriveGearLoad.ssp and dist/OspSystemStructure.xml: structure, the same results under
fmpy.ssp and libcosim, and the physics of the drive - gear - load system.

The system (fracgear.tooling.system.SCENARIO): a PI speed-controlled drive (reference 150 rad/s) starts
the Table 1 train from rest against a crusher load (300 N.m + 0.25 N.m.s²·ω², 20 half-sine impacts
of 100 N.m per second, the first at t = 0 and the second at t = 50 ms); communication step 1e-5 s,
60 ms. Both importers couple Jacobi-style (all FMUs step from the values exchanged at the
previous communication point); every output is 0 at t = 0, so they start alike.

Checks (tolerances stated with each test):
- fmpy.ssp and libcosim (SSP) agree at matching steps (relative to each signal's maximum);
- after the start-up (t >= 20 ms, which includes the second impact) omega_in/omega_out equals the
  train ratio r_2 r_4 / (r_1 r_3) = 5.4241;
- in the quiet window 35-50 ms the tooth forces equal the transmitted torques over the base radii,
  F_1 = tau_in / r_1 and F_2 = -tau_out / r_4;
- energy: the drive's work on the pinion = the load's work + the change of kinetic energy + the
  energy the meshes took (stored and dissipated), ∫F·dδ.
"""
import os
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest
from conftest import exclusive

from fracgear import GearTrain
from fracgear.solvers.base import OUTPUT_NAMES
from fracgear.tooling.system import COMPONENTS, CONNECTIONS, SCENARIO, fmpy_parameter_set, read_parameters

H = 1e-5
N = 6000                      # 60 ms
SIGNALS = [f"gear.{n}" for n in OUTPUT_NAMES] + ["drive.tau", "load.tau"]
TRAIN = GearTrain()           # the SSP binds no gear parameter: Table 1


def _run_fmpy(ssp):
    from fmpy.ssp.simulation import simulate_ssp
    r = simulate_ssp(str(ssp), stop_time=(N - 0.5) * H, step_size=H, parameter_set=fmpy_parameter_set(ssp))
    assert len(r) == N
    # fmpy labels each row with the start of its step; the values are those at its end. Prepend
    # t = 0 (all outputs 0: the system starts from rest, asserted on the libcosim run).
    out = {"time": np.concatenate([[0.0], r["time"] + H])}
    for s in SIGNALS:
        out[s] = np.concatenate([[0.0], r[s]])
    return out


def _run_libcosim(path, n=N):
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.ERROR)
    ex = (CosimExecution.from_ssp_file(str(path), step_size=int(H * 1e9)) if str(path).endswith(".ssp")
          else CosimExecution.from_osp_config_file(str(path)))
    idx = {c: ex.slave_index_from_instance_name(c) for c in COMPONENTS}
    vr = {(c, v.name.decode()): v.reference for c, i in idx.items() for v in ex.slave_variables(i)}
    obs = CosimObserver.create_time_series(buffer_size=n + 2)
    ex.add_observer(obs)
    keys = [tuple(s.split(".")) for s in SIGNALS]
    for c, name in keys:
        obs.start_time_series(idx[c], vr[c, name], CosimVariableType.REAL)
    assert ex.step(step_count=n)
    out = {}
    for (c, name), s in zip(keys, SIGNALS):
        # libcosimpy 0.0.6 drops one sample per step number 0: fetch 0..n-1, then n
        t0, k0, v0 = obs.time_series_real_samples(idx[c], vr[c, name], from_step=0, sample_count=n + 1)
        t1, k1, v1 = obs.time_series_real_samples(idx[c], vr[c, name], from_step=n, sample_count=1)
        assert list(k0) + list(k1) == list(range(n + 1))
        out[s] = np.array(list(v0) + list(v1))
        out["time"] = np.array(list(t0) + list(t1)) * 1e-9
    return out


def _cached(tmp_path_factory, name, compute):
    """Compute once per test run, shared by the xdist workers (file lock, like the FMU build)."""
    run_id = os.environ.get("PYTEST_XDIST_TESTRUNUID")
    base = tmp_path_factory.getbasetemp().parent if run_id else tmp_path_factory.getbasetemp()
    path = base / f"cosim-{run_id or 'single'}-{name}.npz"
    with exclusive(path.with_name(path.name + ".lock")):
        if not path.exists():
            data = compute()
            tmp = path.with_name(path.name + ".part.npz")
            np.savez(tmp, **data)
            tmp.replace(path)
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


@pytest.fixture(scope="module")
def fmpy_run(ssp_file, tmp_path_factory):
    return _cached(tmp_path_factory, "fmpy-ssp", lambda: _run_fmpy(ssp_file))


@pytest.fixture(scope="module")
def cosim_run(ssp_file, tmp_path_factory):
    return _cached(tmp_path_factory, "libcosim-ssp", lambda: _run_libcosim(ssp_file))


@pytest.fixture(params=["fmpy.ssp", "libcosim"])
def run(request, fmpy_run, cosim_run):
    return fmpy_run if request.param == "fmpy.ssp" else cosim_run


# =================================================================================================
def test_ssp_structure(ssp_file):
    from fmpy.ssp.ssd import read_ssd
    ssd = read_ssd(str(ssp_file), validate=True)           # SSP 1.0 schema
    assert ssd.version == "1.0"
    assert [c.name for c in ssd.system.elements] == ["drive", "gear", "load"]
    assert {(c.startElement, c.startConnector, c.endElement, c.endConnector) for c in ssd.system.connections} == {
        ("drive", "tau", "gear", "tau_in"), ("gear", "omega_in", "drive", "omega"),
        ("gear", "omega_out", "load", "omega"), ("load", "tau", "gear", "tau_out")} == set(CONNECTIONS)
    with zipfile.ZipFile(ssp_file) as z:
        names = set(z.namelist())
    assert {"resources/DriveMotor.fmu", "resources/GearTransmission.fmu", "resources/LoadMachine.fmu"} <= names
    params = read_parameters(ssp_file)
    assert params["drive"] == SCENARIO["drive"] and params["load"] == SCENARIO["load"]
    assert params["drive"]["speed_control"] is True and isinstance(params["load"]["fluctuation"], int)


def test_osp_structure(osp_file):
    ns = {"osp": "http://opensimulationplatform.com/MSMI/OSPSystemStructure"}
    root = ET.parse(osp_file).getroot()
    assert root.get("version") == "0.1" and float(root.find("osp:BaseStepSize", ns).text) == H
    sims = {s.get("name"): s for s in root.iterfind("osp:Simulators/osp:Simulator", ns)}
    assert {n: s.get("source") for n, s in sims.items()} == COMPONENTS
    assert all((osp_file.parent / s.get("source")).exists() for s in sims.values())
    for name, s in sims.items():
        values = {iv.get("variable"): iv[0] for iv in s.iterfind("osp:InitialValues/osp:InitialValue", ns)}
        assert set(values) == set(SCENARIO[name])
    conns = [tuple((v.get("simulator"), v.get("name")) for v in c.iterfind("osp:Variable", ns))
             for c in root.iterfind("osp:Connections/osp:VariableConnection", ns)]
    assert {(a[0], a[1], b[0], b[1]) for a, b in conns} == set(CONNECTIONS)


def test_fmpy_ssp_and_libcosim_agree(fmpy_run, cosim_run, osp_file):
    """Same results at matching steps: relative to each signal's maximum, <= 1e-6 (observed ~1e-12)."""
    assert all(cosim_run[s][0] == 0.0 for s in SIGNALS)          # starts from rest in libcosim too
    np.testing.assert_allclose(fmpy_run["time"], cosim_run["time"], rtol=1e-12, atol=1e-15)
    worst = {s: float(np.max(np.abs(fmpy_run[s] - cosim_run[s])) / np.max(np.abs(cosim_run[s]))) for s in SIGNALS}
    assert max(worst.values()) <= 1e-6, worst
    # the OspSystemStructure.xml gives the same system (first 10 ms)
    osp = _run_libcosim(osp_file, n=1000)
    worst_osp = {s: float(np.max(np.abs(osp[s] - cosim_run[s][:1001])) / np.max(np.abs(cosim_run[s][:1001])))
                 for s in SIGNALS}
    assert max(worst_osp.values()) <= 1e-12, worst_osp


def test_speed_ratio_after_the_start_up(run):
    """omega_in/omega_out = 5.4241 within 2e-3 (relative) from t = 20 ms on, impact included."""
    ratio = TRAIN.ratios[2]
    assert ratio == pytest.approx(5.4241, abs=1e-4)
    t, w_in, w_out = run["time"], run["gear.omega_in"], run["gear.omega_out"]
    assert w_in[t <= 0.01].max() > 150.0          # it did start up (and overshoots the reference)
    after = t >= 0.02
    err = np.abs(w_in[after] / w_out[after] / ratio - 1.0)
    assert err.max() <= 2e-3, err.max()
    quiet = (t >= 0.035) & (t < 0.05)
    assert np.abs(w_in[quiet] - 150.0).max() < 0.1  # PI at the reference between the impacts
    impact = (t >= 0.05) & (t < 0.06)
    assert w_in[impact].min() < 149.0              # the impact at 50 ms slows it down


def test_steady_mesh_forces_are_torque_over_base_radius(run):
    """In the quiet window 35-50 ms: F_1 = tau_in/r_1 and F_2 = -tau_out/r_4 within 1e-3 (relative)."""
    r = TRAIN.base_radii
    t = run["time"]
    quiet = np.flatnonzero((t >= 0.035) & (t < 0.05))
    tau_in = run["drive.tau"][quiet - 1]           # held by the gear over the step ending at t
    tau_out = run["load.tau"][quiet - 1]
    f1 = run["gear.F_mesh_1"][quiet] / (tau_in / r[0]) - 1.0
    f2 = run["gear.F_mesh_2"][quiet] / (-tau_out / r[3]) - 1.0
    assert np.abs(f1).max() <= 1e-3 and np.abs(f2).max() <= 1e-3, (np.abs(f1).max(), np.abs(f2).max())
    assert 2000.0 < run["gear.F_mesh_1"][quiet].mean() < 3500.0   # ~90 N.m over 33.7 mm


def energy_balance(run, train=TRAIN):
    """Work of the held torques, kinetic energy, and ∫F dδ by the trapezoid rule."""
    tau_in, tau_out = run["drive.tau"][:-1], run["load.tau"][:-1]   # held over [t_k, t_k+1]
    w_drive = float(np.sum(tau_in * np.diff(run["gear.theta_in"])))
    w_load = float(-np.sum(tau_out * np.diff(run["gear.theta_out"])))
    J = np.array([train.J_1, train.J_2 + train.J_3, train.J_4])
    w = np.column_stack([run[f"gear.omega_{k}"] for k in ("in", "mid", "out")])
    d_kin = float(0.5 * J @ (w[-1] ** 2 - w[0] ** 2))
    e_mesh = 0.0
    for i in (1, 2):
        F, d = run[f"gear.F_mesh_{i}"], run[f"gear.delta_{i}"]
        e_mesh += float(np.sum(0.5 * (F[1:] + F[:-1]) * np.diff(d)))
    return w_drive, w_load, d_kin, e_mesh


def test_energy_balance(run):
    """W_drive = W_load + ΔE_kin + E_mesh: residual <= 1e-8 W_drive and <= 1e-3 E_mesh."""
    w_drive, w_load, d_kin, e_mesh = energy_balance(run)
    residual = w_drive - w_load - d_kin - e_mesh
    assert w_drive > 500.0 and d_kin > 40.0 and e_mesh > 0.0
    assert abs(residual) <= 1e-8 * w_drive, (w_drive, w_load, d_kin, e_mesh, residual)
    assert abs(residual) <= 1e-3 * e_mesh, (e_mesh, residual)
    # the meshes store the elastic energy of the final deflections and dissipate more on top
    d = np.array([run["gear.delta_1"][-1], run["gear.delta_2"][-1]])
    assert e_mesh > 0.5 * float(TRAIN.stiffnesses @ d ** 2)
