"""Bad parameters, bad inputs and bad calls: error status and log messages, never a dead instance
(the error contract of docs/fmu.md).

An invalid parameter set is logged with status Error when initialisation ends. Under FMI 2.0
exitInitializationMode then fails (fmi2Fatal: pythonfmu 0.7.0's doStep can only return Discard,
which importers take for the end of the simulation) and the message also goes to stderr; under
FMI 3.0 every doStep fails with fmi3Error. Either way the instance stays usable (values readable,
a valid FMU state can be restored). The plain ``fmpy simulate`` command exits non-zero and prints
the message in both versions.
"""
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException

DISCARD, ERROR, FATAL = 2, 3, 4


def failed_status(g, kind):
    """Status of a failed doStep: FMI 2.0 always discards; FMI 3.0 reports errors as errors."""
    return DISCARD if (not g.fmi3 or kind == "discard") else ERROR


def errors(g):
    """Messages of status Discard or worse, without pythonfmu's own Fatal note of the exception that
    reports an invalid FMI 2.0 parameter set (it carries no text: pythonfmu 0.7.0 loses it)."""
    return [m for s, m in g.messages if s >= 2 and not m.startswith("Fatal py exception encountered")]


def initialize_invalid(g, **values):
    """Initialise with an invalid parameter set: FMI 2.0 fails exitInitializationMode (Fatal)."""
    if g.fmi3:
        g.initialize(**values)
        return
    with pytest.raises(FMICallException) as e:
        g.initialize(**values)
    assert e.value.status == FATAL and "fmi2ExitInitializationMode" in str(e.value)
    g.time = 0.0


@pytest.mark.parametrize("name, value, words", [
    ("J_1", -1.0, ["J_1", "-1.0", "valid range (0, inf)"]),
    ("c_1", math.nan, ["c_1", "nan", "valid range"]),
    ("alpha_2", 1.5, ["alpha_2", "1.5", "valid range [0, 1]"]),
    ("z_3", 0, ["z_3", "0", "valid range integer in [1, inf)"]),
    ("pressure_angle", 2.0, ["pressure_angle", "2.0", "valid range"]),
    ("solver", "euler", ["solver", "'euler'", "memory, modal, reference"]),
    ("tolerance", 0.5, ["tolerance", "0.5", "valid range [1e-12, 0.01]"]),
    ("omega_out_0", math.inf, ["omega_out_0", "inf"]),
])
def test_invalid_parameter_is_reported_and_steps_fail(fmu_path, open_fmu, name, value, words):
    g = open_fmu(fmu_path)
    initialize_invalid(g, **{name: value})
    msgs = errors(g)
    assert msgs and all(w in msgs[-1] for w in words), g.messages
    assert "invalid parameters" in msgs[-1]
    with pytest.raises(FMICallException) as e:
        g.step(1e-5)
    assert e.value.status == failed_status(g, "error")
    assert all(w in errors(g)[-1] for w in words)
    assert g.get(name if name != "solver" else "tau_in") is not None     # the instance is alive


def test_warning_when_an_invalid_value_is_set(fmu2, open_fmu):
    g = open_fmu(fmu2)
    g.set(J_2=0.0)
    assert g.messages[-1][0] == 1 and "J_2 = 0.0 is out of range" in g.messages[-1][1]
    g.set(J_2=0.004)                                  # corrected before initialisation: fine
    g.initialize()
    g.step(1e-5)
    assert not errors(g)


def test_modal_solver_needs_proportional_coupling(fmu_path, open_fmu):
    g = open_fmu(fmu_path)
    initialize_invalid(g, solver="modal", c_alpha_1=1e6)
    assert "proportional" in errors(g)[-1] and "memory" in errors(g)[-1]
    with pytest.raises(FMICallException):
        g.step(1e-5)


def test_logging_off(fmu_path, open_fmu):
    """With logging off the failure is the same; FMI 2.0 (pythonfmu) then passes no messages,
    FMI 3.0 (pythonfmu3) still passes warnings and errors to the logMessage callback."""
    g = open_fmu(fmu_path, logging=False)
    initialize_invalid(g, J_1=-1.0)
    with pytest.raises(FMICallException) as e:
        g.step(1e-5)
    assert e.value.status == failed_status(g, "error")
    if g.fmi3:
        assert all(s >= 1 for s, _ in g.messages)
    else:
        assert g.messages == []


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_input_fails_the_step_and_keeps_the_state(fmu_path, open_fmu, bad):
    g, twin = open_fmu(fmu_path, name="g"), open_fmu(fmu_path, name="twin")
    for x in (g, twin):
        x.initialize(tau_in=100.0, tau_out=-258.4)
        x.run([1e-5] * 5)
    before = g.outputs()
    g.set(tau_mid=bad)
    with pytest.raises(FMICallException) as e:
        g.step(1e-5)
    # the step did not happen: g.time was not advanced (the FMU checks the communication point)
    assert e.value.status == failed_status(g, "discard")
    assert "tau_mid" in errors(g)[-1] or "finite" in errors(g)[-1]
    assert np.array_equal(g.outputs(), before)
    g.set(tau_mid=0.0)
    assert np.array_equal(g.step(1e-5), twin.step(1e-5))      # nothing was corrupted


@pytest.mark.parametrize("h", [0.0, -1e-5, math.nan])
def test_bad_step_size_fails_the_step(fmu2, open_fmu, h):
    g = open_fmu(fmu2)
    g.initialize(tau_in=100.0)
    before = g.step(1e-5)
    with pytest.raises(FMICallException) as e:
        g.fmu.doStep(g.time, h)
    assert e.value.status == DISCARD and "step size" in errors(g)[-1]
    assert np.array_equal(g.outputs(), before)


def test_reference_solver_rejects_a_changed_step_size(fmu3, open_fmu):
    g = open_fmu(fmu3)
    g.initialize(solver="reference")
    g.step(1e-5)
    with pytest.raises(FMICallException) as e:
        g.step(2e-5)
    assert e.value.status == DISCARD and "constant step" in errors(g)[-1]
    g.step(1e-5)                     # the constant step still works (g.time was not advanced)


def test_parameters_are_fixed_after_initialisation(fmu_path, open_fmu):
    g = open_fmu(fmu_path)
    g.initialize()
    g.set(J_1=0.001837)              # re-applying the same value is accepted
    g.step(1e-5)
    g.set(J_1=0.005, solver="modal")
    assert g.get("J_1") == 0.001837 and g.get("solver") == "memory"
    assert sum("fixed parameter" in m for m in errors(g)) == 2
    with pytest.raises(FMICallException):     # error state (the FMI status would be Error)
        g.step(1e-5)                          # details: test_error_state_with_logging_off below


def test_type_mismatch_in_get_is_logged_not_fatal(fmu2, open_fmu):
    g = open_fmu(fmu2)
    g.initialize()
    value = g.fmu.getReal([g.vr["z_1"]])[0]         # an Integer variable read as Real
    assert math.isnan(value) and "not real variables" in errors(g)[-1]
    g.step(1e-5)


def test_percent_signs_in_messages_survive(fmu2, open_fmu):
    g = open_fmu(fmu2)
    initialize_invalid(g, solver="100%d")
    assert "'100%d'" in errors(g)[-1]


PLAIN_FMPY_CASES = [          # (start values, words the printed message must contain)
    (["alpha_1", "1.5"], ["alpha_1 = 1.5", "valid range [0, 1]"]),
    (["J_1", "-1"], ["J_1 = -1.0", "valid range (0, inf) kg.m2"]),
    (["solver", "foo"], ["solver = 'foo'", "memory, modal, reference"]),
    (["tolerance", "0"], ["tolerance = 0.0", "valid range [1e-12, 0.01]"]),
    (["alpha_1", "nan"], ["alpha_1 = nan", "valid range [0, 1]"]),
    (["solver", "modal", "c_alpha_1", "1e6"], ["solver = 'modal' needs proportional coupling", "c_alpha_1/c_1"]),
]


@pytest.mark.parametrize("start, words", PLAIN_FMPY_CASES, ids=lambda x: "-".join(x) if isinstance(x[0], str) else "")
def test_plain_fmpy_simulate_with_an_invalid_parameter(fmu_path, tmp_path, start, words):
    """What a user gets from the plain command line: a non-zero exit and the message naming the
    parameter, the value and the valid range (FMI 2.0 on stderr, FMI 3.0 through fmpy's logger)."""
    fmpy = str(Path(sys.executable).with_name("fmpy"))
    proc = subprocess.run([fmpy, "simulate", str(fmu_path), "--start-values", *start,
                           "--output-file", str(tmp_path / "out.csv")], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1, (proc.returncode, proc.stdout[-2000:], proc.stderr[-2000:])
    lines = [x for x in (proc.stdout + proc.stderr).splitlines() if "invalid parameters:" in x]
    assert lines and all(w in lines[0] for w in words), proc.stdout[-2000:] + proc.stderr[-2000:]
    failing = "fmi3DoStep failed with status 3" if "fmi3" in fmu_path.name else "fmi2ExitInitializationMode failed"
    assert failing in proc.stderr
    assert not (tmp_path / "out.csv").exists()       # no result that looks like a simulation


# --- the error state and a failure through fmpy's high-level API ------------------------------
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


# --- the error contract of docs/fmu.md over every Python FMU ----------------------------------------
CONTRACT = {   # FMU fixture -> (an invalid value, a fixed parameter and another value, an input and a good value)
    "fmu2": ({"J_1": -1.0}, ("c_1", 1e9), ("tau_in", 100.0)),
    "fmu3": ({"J_1": -1.0}, ("c_1", 1e9), ("tau_in", 100.0)),
    "drive_fmu": ({"s_breakdown": 2.0}, ("K_p", 3.0), ("omega", 100.0)),
    "load_fmu": ({"T_mean": -1.0}, ("T_mean", 10.0), ("omega", 20.0)),
}


@pytest.mark.parametrize("which", sorted(CONTRACT))
def test_error_contract_of_every_fmu(which, request, open_fmu):
    """One contract for the gear (FMI 2.0 and 3.0) and both machines: an invalid parameter set,
    a non-finite input, a fixed parameter changed after initialisation."""
    path = request.getfixturevalue(which)
    bad, (fixed, other), (name, good) = CONTRACT[which]
    g = open_fmu(path, name="invalid")
    initialize_invalid(g, **bad)
    (key, value), = bad.items()
    assert any(m.startswith(f"invalid parameters: {key} = {value!r} is out of range; valid range")
               for m in errors(g)), g.messages
    with pytest.raises(FMICallException) as e:
        g.step(1e-5)
    assert e.value.status == failed_status(g, "error") and errors(g)[-1].startswith("cannot step: invalid parameters")
    assert g.get(key) == value                               # alive, the value reads back

    g = open_fmu(path, name="inputs")
    g.initialize(**{name: good})
    g.step(1e-5)
    state, t, before = g.state(), g.time, g.outputs()
    g.set(**{name: math.nan})
    with pytest.raises(FMICallException) as e:
        g.step(1e-5)
    assert e.value.status == DISCARD and "rejected, state unchanged" in errors(g)[-1]
    g.set(**{name: good})
    g.set(**{fixed: other})                                  # the error state ...
    assert "is a fixed parameter" in errors(g)[-1]
    with pytest.raises(FMICallException) as e:
        g.step(1e-5)
    assert e.value.status == failed_status(g, "error")
    g.restore(state, time=t)                                 # ... until a valid state is restored
    assert np.array_equal(g.outputs(), before)
    g.step(1e-5)
