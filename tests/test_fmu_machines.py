"""The companion machine FMUs (DriveMotor.fmu, LoadMachine.fmu): modelDescription contract, validators,
FMU = library, feed-through, state rollback and serialisation. Their error contract (invalid
parameters, inputs, calls) is in tests/test_fmi_contract.py with the gear FMUs'."""
import math
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest
from conftest import load_module
from fmpy.fmi1 import FMICallException

from fracgear.fmi.machines import DRIVE, LOAD
from fracgear.model.machines import DRIVE_PARAMETERS, LOAD_PARAMETERS, ElectricDrive, LoadTorque
from fracgear.parameters import Switch

ROOT = Path(__file__).resolve().parents[1]
ERROR = 3


def _md(path):
    with zipfile.ZipFile(path) as z:
        return ET.fromstring(z.read("modelDescription.xml"))


def test_fmpy_validate_and_fmutool_check(machine_fmu):
    proc = subprocess.run([sys.executable, "-m", "fmpy", "validate", str(machine_fmu)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and "No problems found" in proc.stdout, proc.stdout + proc.stderr
    ok, text = load_module(ROOT / "build_fmu.py", "build_fmu").validate_fmutool(machine_fmu)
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
    package = f"resources/{load_module(ROOT / 'build_fmu.py', 'build_fmu').bundled_package(name)}"
    assert {f"resources/{name}.py", f"{package}/model/machines.py", f"{package}/fmi/slave.py",
            f"{package}/fmi/machines.py"} <= names


def test_drive_fmu_equals_library(drive_fmu, open_fmu):
    params = dict(speed_control=True, K_p=2.0, K_i=300.0, T_e=5e-4, tau_0=10.0, tau_i_0=5.0)
    g = open_fmu(drive_fmu)
    g.initialize(**params, omega=3.0)
    st = ElectricDrive(**params).start()
    assert g.get("tau") == st.torque(3.0) == 10.0
    rng = np.random.default_rng(1)
    for k in range(300):
        w = 150.0 * (1 - math.exp(-k / 60)) + rng.normal(0, 2.0)
        h = 1e-5 if k % 7 else 3e-5
        g.set(omega=w)
        st.advance(h, w)
        assert g.step(h)[0] == st.torque(w)
    assert not [m for m in g.messages if m[0] > 1], g.messages


def test_load_fmu_equals_library_with_feedthrough(load_fmu, open_fmu):
    g = open_fmu(load_fmu)
    g.initialize(start_time=0.5, T_fluct=80.0, t_fluct_start=0.5, omega=10.0)
    ld = LoadTorque(T_fluct=80.0, t_fluct_start=0.5)
    assert g.get("tau") == ld.torque(0.5, 10.0)
    t, w = 0.5, 10.0
    for _ in range(200):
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


def test_non_finite_input_shows_in_the_feedthrough_output(load_fmu, open_fmu):
    """The load's torque follows its speed input at once (feed-through): a non-finite speed gives a
    non-finite torque to read, the step with it is refused (tests/test_fmi_contract.py), and the
    corrected input steps on from the old state; a fixed parameter set later keeps its value."""
    g = open_fmu(load_fmu)
    g.initialize(omega=20.0, fluctuation=1)
    g.step(1e-4)
    with pytest.raises(FMICallException) as e:
        g.step(1e-4, omega=math.inf)
    assert e.value.status == ERROR              # the contract (docs/fmu.md, Error contract)
    assert not math.isfinite(g.get("tau"))     # the output of a non-finite input
    again = g.step(1e-4, omega=20.0)           # corrected input: the step succeeds from the old state
    assert again[0] == pytest.approx(LoadTorque(fluctuation=1).torque(2e-4, 20.0), rel=1e-13)
    g.set(T_mean=10.0)                         # fixed parameter after initialisation: refused
    assert "cannot be changed after initialisation" in g.messages[-1][1] and g.get("T_mean") == 300.0


def test_docs_list_every_machine_variable():
    text = (ROOT / "docs" / "cosimulation.md").read_text(encoding="utf-8")
    missing = [v.name for spec in (DRIVE, LOAD) for v in spec.variables if f"`{v.name}`" not in text]
    assert not missing, f"docs/cosimulation.md does not mention {missing}"
