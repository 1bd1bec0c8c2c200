"""Companion machines: the library models (fracgear.machines) and their FMUs (DriveMotor.fmu,
LoadMachine.fmu): laws, exact stepping, validation, modelDescription contract, validators,
FMU = library, state rollback and serialisation, error handling."""
import math
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException

from fracgear.machines import (DC_SHUNT, DRIVE_PARAMETERS, IMPACTS, LOAD_PARAMETERS, NO_FLUCTUATION, SINE, DriveMotor,
                               LoadMachine, Switch)

ROOT = Path(__file__).resolve().parents[1]
DISCARD = 2


def _build_module():
    import importlib.util
    spec = importlib.util.spec_from_file_location("build_fmu", ROOT / "build_fmu.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


# =================================================================================================
# library
# =================================================================================================
@pytest.mark.parametrize("cls, params", [(DriveMotor, DRIVE_PARAMETERS), (LoadMachine, LOAD_PARAMETERS)])
def test_defaults_are_the_parameter_metadata(cls, params):
    assert [f.name for f in fields(cls)] == [p.name for p in params]
    obj = cls()
    for p in params:
        assert getattr(obj, p.name) == p.default, p.name
        assert p.description and (isinstance(p, Switch) or p.unit), p.name


@pytest.mark.parametrize("cls, kwargs, words", [
    (DriveMotor, {"s_breakdown": 0.0}, ["s_breakdown", "0.0", "(0, 1]"]),
    (DriveMotor, {"T_max": -5.0}, ["T_max", "-5.0", "(0, inf)"]),
    (DriveMotor, {"characteristic": 3}, ["characteristic", "3", "integer in [1, 2]"]),
    (DriveMotor, {"omega_ref": math.nan}, ["omega_ref", "nan"]),
    (DriveMotor, {"speed_control": "maybe"}, ["speed_control", "maybe", "true, false"]),
    (LoadMachine, {"k_quadratic": -0.1}, ["k_quadratic", "-0.1", "[0, inf)"]),
    (LoadMachine, {"fluctuation": 5}, ["fluctuation", "5", "[0, 2]"]),
    (LoadMachine, {"impact_duration": 0.1, "f_fluct": 20.0}, ["impact_duration", "0.1", "1/f_fluct"]),
])
def test_invalid_parameters_raise_naming_parameter_value_and_range(cls, kwargs, words):
    with pytest.raises(ValueError) as e:
        cls(**kwargs)
    assert all(w in str(e.value) for w in words), str(e.value)


def test_unknown_parameter_names():
    with pytest.raises(ValueError, match="unknown DriveMotor parameter.*K_d"):
        DriveMotor.from_dict({"K_d": 1.0})
    assert LoadMachine.from_dict({"T_mean": 10.0}).T_mean == 10.0


def test_kloss_characteristic():
    d = DriveMotor()
    w0, sb, tb = d.omega_0, d.s_breakdown, d.T_breakdown
    assert d.characteristic_torque(w0) == 0.0
    assert d.characteristic_torque(w0 * (1 - sb)) == pytest.approx(tb, rel=1e-14)       # breakdown
    assert d.characteristic_torque(w0 * (1 + sb)) == pytest.approx(-tb, rel=1e-14)      # generator
    s = 0.03
    assert d.characteristic_torque(w0 * (1 - s)) == pytest.approx(2 * tb / (s / sb + sb / s), rel=1e-14)
    w = d.nominal_slip_speed(100.0)                     # inverse on the stable branch
    assert w0 * (1 - sb) < w < w0 and d.characteristic_torque(w) == pytest.approx(100.0, rel=1e-12)
    assert d.steady_torque(0.0) == pytest.approx(2 * tb / (1 / sb + sb))                 # starting torque
    dc = DriveMotor(characteristic=DC_SHUNT, T_stall=2000.0, T_max=5000.0)
    assert dc.characteristic_torque(0.5 * w0) == pytest.approx(1000.0)
    assert DriveMotor(characteristic=DC_SHUNT, T_stall=2000.0).steady_torque(0.0) == 250.0   # current limit


def _reference_drive(d: DriveMotor, omega, t_end, dt=1e-6):
    """Independent fine integration of the PI + limit + lag equations (for the tests): the demand
    at the middle of each substep drives the exact lag over the substep (second order where smooth)."""
    tau, z = d.tau_0, d.tau_i_0
    e = d.omega_ref - omega
    for _ in range(int(round(t_end / dt))):
        if d.speed_control:
            u = d.K_p * e + z
            integrating = not ((u >= d.T_max and e > 0) or (u <= -d.T_max and e < 0))
            rate = d.K_i * e if integrating else 0.0
            dem = max(-d.T_max, min(d.T_max, u + 0.5 * rate * dt))
            z_new = z + rate * dt
            for lim in (d.T_max, -d.T_max):      # entering the limit within the substep: stop there
                if (u - lim) * (d.K_p * e + z_new - lim) < 0 and abs(u) <= d.T_max:
                    z_new = lim - d.K_p * e
            z = z_new
        else:
            dem = d.steady_torque(omega)
        tau = dem + (tau - dem) * math.exp(-dt / d.T_e) if d.T_e > 0 else dem
    if d.T_e == 0 and d.speed_control:
        tau = max(-d.T_max, min(d.T_max, d.K_p * e + z))     # no lag: the demand at the end
    return tau, z


@pytest.mark.parametrize("kwargs, omega", [
    (dict(speed_control=True), 110.0),                    # linear ramp, at the limit after 19 ms
    (dict(speed_control=True, K_i=2000.0, tau_i_0=400.0, tau_0=250.0), 160.0),  # beyond the limit, back in at 6.75 ms
    (dict(speed_control=True, K_i=4000.0, T_max=100.0), 145.0),    # at the limit after 4.6 ms
    (dict(speed_control=True, K_i=20000.0, tau_i_0=400.0), 160.0),  # +limit, across the band, -limit
    (dict(speed_control=True, T_e=0.0), 130.0),                    # no lag
    (dict(), 140.0),                                               # Kloss characteristic with lag
])
def test_drive_steps_exactly_for_a_held_speed(kwargs, omega):
    d = DriveMotor(**kwargs)
    one = d.stepper()
    one.step(0.02, omega)
    many = d.stepper()
    for _ in range(2000):
        many.step(1e-5, omega)
    assert many.tau == pytest.approx(one.tau, rel=1e-11, abs=1e-9)   # independent of the subdivision
    assert many.z == pytest.approx(one.z, rel=1e-11, abs=1e-9)
    tau, z = _reference_drive(d, omega, 0.02)
    assert one.tau == pytest.approx(tau, rel=1e-5, abs=1e-4)
    assert one.z == pytest.approx(z, rel=1e-5, abs=1e-4)
    assert abs(one.tau) <= d.T_max * (1 + 1e-12)


def test_drive_state_and_input_checks():
    st = DriveMotor(speed_control=True).stepper()
    st.step(1e-3, 50.0)
    saved = st.get_state()
    st.step(1e-3, 60.0)
    after = (st.tau, st.z, st.time)
    st.set_state(saved)
    st.step(1e-3, 60.0)
    assert (st.tau, st.z, st.time) == after
    with pytest.raises(ValueError, match="omega"):
        st.step(1e-3, math.nan)
    with pytest.raises(ValueError, match="step size"):
        st.step(0.0, 1.0)
    assert (st.tau, st.z, st.time) == after
    with pytest.raises(ValueError, match="different parameters"):
        DriveMotor(K_p=2.0).stepper().set_state(saved)


def test_load_torque_law():
    ld = LoadMachine(T_mean=300.0, k_linear=2.0, k_quadratic=0.25, omega_smooth=1.0, fluctuation=NO_FLUCTUATION)
    assert ld.torque(0.0, 20.0) == pytest.approx(-(300 + 2 * 20 + 0.25 * 400))
    assert ld.torque(0.0, -20.0) == pytest.approx(300 + 2 * 20 + 0.25 * 400)     # always resists
    assert ld.torque(0.0, 0.0) == 0.0 and ld.torque(0.0, 0.5) == pytest.approx(-(150 + 1 + 0.0625))
    imp = LoadMachine(fluctuation=IMPACTS, T_fluct=100.0, f_fluct=20.0, impact_duration=5e-3, t_fluct_start=0.01)
    assert imp.fluctuation_torque(0.005) == 0.0                     # before the start
    assert imp.fluctuation_torque(0.0125) == pytest.approx(100.0)   # middle of the first impact
    assert imp.fluctuation_torque(0.0625) == pytest.approx(100.0)   # ... and of the second
    assert imp.fluctuation_torque(0.02) == 0.0                      # between impacts
    t = np.linspace(0.0, 0.2, 200001)
    f = np.array([imp.fluctuation_torque(x) for x in t])
    assert np.max(np.abs(np.diff(f))) < 100.0 * math.pi / 5e-3 * 1e-6 * 1.01   # continuous (Lipschitz)
    period = (t >= 0.01) & (t < 0.06)
    assert f[period].mean() == pytest.approx(100.0 * 2 / math.pi * 5e-3 * 20.0, rel=1e-3)
    assert imp.steady_speed_torque(30.0) == pytest.approx(imp.resisting_torque(0.02, 30.0) + f[period].mean(), rel=1e-3)
    sine = LoadMachine(fluctuation=SINE, T_fluct=50.0, f_fluct=10.0)
    assert sine.fluctuation_torque(0.025) == pytest.approx(50.0)
    assert sine.torque(0.025, 10.0) == pytest.approx(-(300 + 50 + 25))


# =================================================================================================
# FMUs
# =================================================================================================
def _md(path):
    with zipfile.ZipFile(path) as z:
        return ET.fromstring(z.read("modelDescription.xml"))


def test_fmpy_validate_and_fmutool_check(machine_fmu):
    proc = subprocess.run([sys.executable, "-m", "fmpy", "validate", str(machine_fmu)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and "No problems found" in proc.stdout, proc.stdout + proc.stderr
    ok, text = _build_module().validate_fmutool(machine_fmu)
    assert ok and "compliant with FMI-2.0" in text and "No semantic error" in text, text


def test_model_description_contract(machine_fmu):
    root = _md(machine_fmu)
    name = machine_fmu.stem
    params = DRIVE_PARAMETERS if name == "DriveMotor" else LOAD_PARAMETERS
    cs = root.find("CoSimulation")
    assert cs.get("modelIdentifier") == name and root.get("fmiVersion") == "2.0"
    for flag in ("canHandleVariableCommunicationStepSize", "canGetAndSetFMUstate", "canSerializeFMUstate"):
        assert cs.get(flag) == "true", flag
    units = {u.get("name") for u in root.find("UnitDefinitions")}
    svs = list(root.find("ModelVariables"))
    by_name = {sv.get("name"): sv for sv in svs}
    assert list(by_name) == [p.name for p in params] + ["omega", "tau"]
    for sv in svs:
        t = sv[0]
        assert sv.get("description"), sv.get("name")
        if t.tag == "Real":
            assert t.get("unit") in units, sv.get("name")
    for p in params:
        sv = by_name[p.name]
        assert (sv.get("causality"), sv.get("variability"), sv.get("initial")) == ("parameter", "fixed", "exact")
        t = sv[0]
        if isinstance(p, Switch):
            assert t.tag == "Boolean" and t.get("start") == ("true" if p.default else "false")
        else:
            assert t.tag == ("Integer" if p.integer else "Real") and float(t.get("start")) == p.default
            if not p.integer:
                assert t.get("unit") == p.unit
    assert (by_name["omega"].get("causality"), by_name["omega"][0].get("unit")) == ("input", "rad/s")
    assert (by_name["tau"].get("causality"), by_name["tau"][0].get("unit")) == ("output", "N.m")
    # direct feed-through declared: tau depends on omega
    out = root.find("ModelStructure/Outputs/Unknown")
    assert int(out.get("index")) == svs.index(by_name["tau"]) + 1
    assert out.get("dependencies") == str(svs.index(by_name["omega"]) + 1)
    with zipfile.ZipFile(machine_fmu) as z:
        names = set(z.namelist())
        assert z.read("resources/slavemodule.txt").decode().strip() == name
    assert {f"resources/{name}.py", "resources/fracgear/machines.py", "resources/fracgear/fmi_machines.py"} <= names


def test_drive_fmu_equals_library(drive_fmu, open_fmu):
    params = dict(speed_control=True, K_p=2.0, K_i=300.0, T_e=5e-4, tau_0=10.0, tau_i_0=5.0)
    g = open_fmu(drive_fmu)
    g.initialize(**params, omega=3.0)
    st = DriveMotor(**params).stepper()
    assert g.get("tau") == st.torque(3.0) == 10.0
    rng = np.random.default_rng(1)
    for k in range(300):
        w = 150.0 * (1 - math.exp(-k / 60)) + rng.normal(0, 2.0)
        h = 1e-5 if k % 7 else 3e-5
        g.set(omega=w)
        st.step(h, w)
        assert g.step(h)[0] == st.torque(w)
    assert not [m for m in g.messages if m[0] > 1], g.messages


def test_load_fmu_equals_library_with_feedthrough(load_fmu, open_fmu):
    g = open_fmu(load_fmu)
    g.initialize(start_time=0.5, T_fluct=80.0, t_fluct_start=0.5, omega=10.0)
    ld = LoadMachine(T_fluct=80.0, t_fluct_start=0.5)
    assert g.get("tau") == ld.torque(0.5, 10.0)
    t, w = 0.5, 10.0
    for k in range(200):
        g.step(2.5e-4)
        t += 2.5e-4
        assert g.get("tau") == pytest.approx(ld.torque(t, w), rel=1e-13, abs=1e-12)
        w += 0.1
        g.set(omega=w)                         # feed-through: the output follows the input at once
        assert g.get("tau") == pytest.approx(ld.torque(t, w), rel=1e-13, abs=1e-12)
    assert not [m for m in g.messages if m[0] > 1], g.messages


def _drive_steps(g, n, k0=0):
    out = []
    for k in range(k0, k0 + n):
        out.append(g.step(1e-5, omega=100.0 + 20.0 * math.sin(0.3 * k))[0])
    return np.array(out)


def test_rollback_and_serialisation_bit_for_bit(machine_fmu, open_fmu):
    params = dict(speed_control=True, tau_i_0=20.0) if machine_fmu.stem == "DriveMotor" else dict(f_fluct=200.0)
    a = open_fmu(machine_fmu, name="a")
    a.initialize(**params)
    _drive_steps(a, 10)
    t_saved = a.time
    state = a.state()
    first = _drive_steps(a, 30, k0=10)
    a.restore(state, time=t_saved)
    assert np.array_equal(_drive_steps(a, 30, k0=10), first)
    data = a.serialize(state)
    a.free_state(state)
    b = open_fmu(machine_fmu, name="b")          # default parameters
    b.initialize()
    b.restore(b.deserialize(data), time=t_saved)
    assert np.array_equal(_drive_steps(b, 30, k0=10), first)
    for m in (a, b):
        assert not [x for x in m.messages if x[0] > 1], m.messages


def test_invalid_parameter_fails_every_step_but_the_instance_lives(drive_fmu, open_fmu):
    g = open_fmu(drive_fmu)
    g.set(s_breakdown=2.0)
    assert g.messages[-1][0] == 1 and "s_breakdown = 2.0 is out of range" in g.messages[-1][1]
    g.initialize()
    errors = [m for s, m in g.messages if s >= 2]
    assert errors and "invalid parameters" in errors[-1] and "s_breakdown" in errors[-1]
    with pytest.raises(FMICallException) as e:
        g.step(1e-5)
    assert e.value.status == DISCARD
    assert g.get("T_max") == 250.0


def test_bad_input_and_late_parameter(load_fmu, open_fmu):
    g = open_fmu(load_fmu)
    g.initialize(omega=20.0, fluctuation=1)
    g.step(1e-4)
    with pytest.raises(FMICallException) as e:
        g.step(1e-4, omega=math.inf)
    assert e.value.status == DISCARD and "omega" in g.messages[-1][1] and "state unchanged" in g.messages[-1][1]
    assert math.isnan(g.get("tau"))            # the output of a non-finite input
    again = g.step(1e-4, omega=20.0)           # corrected input: the step succeeds from the old state
    assert again[0] == pytest.approx(LoadMachine(fluctuation=1).torque(2e-4, 20.0), rel=1e-13)
    g.set(T_mean=10.0)                         # fixed parameter after initialisation: ignored
    assert "cannot be changed after initialisation" in g.messages[-1][1] and g.get("T_mean") == 300.0


def test_docs_list_every_machine_variable():
    from fracgear.fmi_machines import DRIVE_SPEC, LOAD_SPEC
    text = (ROOT / "docs" / "cosimulation.md").read_text(encoding="utf-8")
    missing = [v.name for spec in (DRIVE_SPEC, LOAD_SPEC) for v in spec.variables if f"`{v.name}`" not in text]
    assert not missing, f"docs/cosimulation.md does not mention {missing}"
