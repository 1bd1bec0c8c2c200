"""Reliability battery: bad parameters, bad inputs, bad calls and bad states against the built
FMUs, every case in a separate process (so that a Fatal or a crash in one case cannot hide the
others), through fmpy's FMU2Slave/FMU3Slave and libcosim.

The processes are forked from a "zygote" that has imported numpy, scipy, fmpy and libcosimpy
once (a fresh interpreter per case costs ~2 s): each case's process loads the FMUs itself (and so
the fracgear copy bundled in them), runs the case and exits; the zygote reports its exit status.

Each child process runs one case against both FMUs (FMI 2.0 and 3.0; libcosim: FMI 2.0 only),
prints one JSON line with the FMI statuses it saw, the log messages and the outputs, and must exit
normally. The parent checks the error contract of docs/fmu.md: the failure is reported with the
expected status (an invalid parameter set: FMI 2.0 exitInitializationMode fails with Fatal, the
only failure pythonfmu 0.7.0 can report there, then doStep Discards; FMI 3.0 doStep Error; a bad
input or call: Discard resp. Error), one log line names the parameter, the value and the valid
range, nothing else is Fatal, the outputs stay finite, and the instance is still alive (its values
can be read, it terminates and frees cleanly).

Run a single case by hand in a fresh interpreter: python tests/test_reliability_battery.py '<json spec>'
(see the spawn fixture for the spec).
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import traceback
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
MARK = "@@RESULT@@"
OK, WARNING, DISCARD, ERROR, FATAL = 0, 1, 2, 3, 4
ENV = {**os.environ, **{v: os.environ.get(v, "1") for v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS",
                                                               "MKL_NUM_THREADS")}}
NAN, INF = math.nan, math.inf


# =================================================================================================
# the child side
# =================================================================================================
def _open(path, unzip, name, logging=True):
    from fracgear.tooling.fmpy_driver import Instance
    return Instance(path, logging=logging, name=name, unzip_dir=unzip)


def _try(fn, *args, **kwargs):
    """(status, value): 0 and the result, or the FMI status of the FMICallException."""
    from fmpy.fmi1 import FMICallException
    try:
        return OK, fn(*args, **kwargs)
    except FMICallException as e:
        return int(e.status), None


def _finite(values) -> bool:
    return all(math.isfinite(float(x)) for x in values)


def _close(g, r):
    st, _ = _try(g.fmu.terminate)
    r["terminate"] = st
    g.fmu.freeInstance()
    r["freed"] = True


def child_parameters(spec, kind, path, unzip):
    """Set the values (before initialisation ends), initialise, try to step twice."""
    g = _open(path, unzip, f"bad-{kind}")
    r = {}
    r["init"], _ = _try(g.initialize, **spec["values"])
    r["steps"] = [_try(g.step, 1e-5)[0] for _ in range(2)]
    r["outputs_finite"] = _finite(g.outputs())
    r["readback"] = {n: g.get(n) for n in spec["values"]}
    r["messages"] = g.messages
    _close(g, r)
    return r


def _instance_and_twin(path, unzip, name, twin_name, steps):
    """Two instances run alike for `steps` steps: (instance, twin, saved state, its time, outputs)."""
    g, twin = _open(path, unzip, name), _open(path, unzip, twin_name)
    for x in (g, twin):
        x.initialize(tau_in=100.0, tau_out=-258.4)
        for _ in range(steps):
            x.step(1e-5)
    return g, twin, g.state(), g.time, g.outputs()


def child_input(spec, kind, path, unzip):
    """5 good steps, then steps with a bad input; then correct the input or roll back."""
    import numpy as np
    g, twin, saved, t_saved, before = _instance_and_twin(path, unzip, f"in-{kind}", f"twin-{kind}", 5)
    r = {"steps": [], "outputs_finite": True}
    for value in spec["bad"]:
        g.set(**{spec["input"]: value})
        status, out = _try(g.step, 1e-5)
        out = g.outputs()
        r["steps"].append(status)
        r["outputs_finite"] &= _finite(out)
        if status != OK:
            r.setdefault("unchanged_after_reject", True)
            r["unchanged_after_reject"] &= bool(np.array_equal(out, before))
        before = out
    # recovery 1: roll back to the state saved before the bad inputs and repeat the good steps
    g.restore(saved, time=t_saved)
    g.set(tau_in=100.0, tau_mid=0.0, tau_out=-258.4)
    a = np.array([g.step(1e-5) for _ in range(3)])
    b = np.array([twin.step(1e-5) for _ in range(3)])
    r["rollback_exact"] = bool(np.array_equal(a, b))
    r["messages"] = g.messages
    _close(g, r)
    _close(twin, {})
    return r


def child_call(spec, kind, path, unzip):
    """A call the FMI standard answers with Error: the instance must refuse to step until a valid
    state is restored (then continue exactly), and come back fresh after a reset."""
    import numpy as np
    g, twin, saved, t_saved, before = _instance_and_twin(path, unzip, f"call-{kind}", f"twin-{kind}", 3)
    f = g.fmu
    r = {}
    what = spec["call"]
    if what == "fixed_parameter":
        r["call"], _ = _try(g.set, J_1=0.003)
    elif what == "output":
        r["call"], _ = _try(g.set, F_mesh_1=1.0)
    elif what == "unknown_vr":
        r["call"], _ = _try(f.setFloat64 if g.fmi3 else f.setReal, [9999], [1.0])
    elif what == "wrong_type":                      # an Integer variable set as Real
        r["call"], _ = _try(f.setFloat64 if g.fmi3 else f.setReal, [g.vr["z_1"]], [50.0])
    elif what == "time":                            # doStep from a communication point the FMU is not at
        r["call"], _ = _try(f.doStep, g.time - 1e-5, 1e-5)
        r["time_step"] = r["call"]
    elif what in ("garbage_state", "truncated_state", "foreign_state", "tampered_state"):
        from fracgear.fmi.state_codec import state_from_bytes, state_to_bytes
        data = g.serialize(saved)
        if what == "garbage_state":
            data = b"\x00garbage" * 10
        elif what == "truncated_state":
            data = data[:len(data) // 2]
        elif what == "foreign_state":               # a state of the other FMI version's FMU
            other = _open(spec["other_path"], spec["other_unzip"], f"other-{kind}")
            other.initialize(tau_in=100.0, tau_out=-258.4)
            other.step(1e-5)
            data = other.serialize(other.state())
        else:                                       # values of another parameter set, memory of this one
            st = state_from_bytes(data)
            st["values"]["J_1"] = 0.003
            data = state_to_bytes(st)
        status, state = _try(g.deserialize, data)
        r["deserialize"] = status
        r["call"], _ = _try(g.restore, state)
    else:
        raise ValueError(what)
    r["outputs_unchanged"] = bool(np.array_equal(g.outputs(), before))
    r["steps"] = [_try(g.step, 1e-5)[0] for _ in range(2)]
    r["outputs_unchanged"] &= bool(np.array_equal(g.outputs(), before))
    g.restore(saved, time=t_saved)
    a = np.array([g.step(1e-5) for _ in range(3)])
    b = np.array([twin.step(1e-5) for _ in range(3)])
    r["restore_exact"] = bool(np.array_equal(a, b))
    # a reset gives a fresh instance again
    status, _ = _try(f.reset)
    r["reset"] = status
    fresh = _open(spec["path"], unzip, f"fresh-{kind}")
    for x in (g, fresh):
        x.time = 0.0
        x.initialize(tau_in=50.0)
    r["reset_exact"] = bool(np.array_equal(np.array([g.step(1e-5) for _ in range(3)]),
                                           np.array([fresh.step(1e-5) for _ in range(3)])))
    r["messages"] = g.messages
    for x in (g, twin, fresh):
        _close(x, r)
    return r


def child_libcosim(spec):
    """libcosim (FMI 2.0): initial values / an override of an input; then a healthy execution in the
    same process must still work."""
    from conftest import libcosim_initial_values
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.WARNING)
    outputs = ["omega_in", "omega_out", "F_mesh_1", "F_mesh_2"]

    def execution(values):
        ex = CosimExecution.from_step_size(step_size=10_000)
        idx = ex.add_local_slave(CosimLocalSlave(fmu_path=spec["path"], instance_name="gear"))
        v = {x.name.decode(): x for x in ex.slave_variables(idx)}
        libcosim_initial_values(ex, idx, v, values)
        obs = CosimObserver.create_last_value()
        ex.add_observer(obs)
        return ex, idx, v, obs

    r = {}
    ex, idx, v, obs = execution(spec.get("values", {}))
    refs = [v[n].reference for n in outputs]
    if "bad" in spec:                       # good steps, then an override with a bad torque
        r["good"] = bool(ex.step(step_count=5))
        before = obs.last_real_values(idx, refs)
        manip = CosimManipulator.create_override()
        ex.add_manipulator(manip)
        manip.slave_real_values(idx, [v[spec["input"]].reference], [spec["bad"]])
        r["step"] = bool(ex.step(step_count=1))
        after = obs.last_real_values(idx, refs)
        r["unchanged"] = before == after
    else:
        r["step"] = bool(ex.step(step_count=5))
        after = obs.last_real_values(idx, refs)
    r["outputs_finite"] = _finite(after)
    # the importer process and other executions are unaffected
    ex2, idx2, v2, obs2 = execution({"tau_in": 100.0, "tau_out": -258.4})
    r["healthy_step"] = bool(ex2.step(step_count=5))
    r["healthy_finite"] = _finite(obs2.last_real_values(idx2, [v2[n].reference for n in outputs]))
    return r


def child_main(spec):
    out = {}
    if spec["case"] == "libcosim":
        out["fmi2"] = child_libcosim(spec)
    else:
        fn = {"parameters": child_parameters, "input": child_input, "call": child_call}[spec["case"]]
        for kind in spec["kinds"]:
            s = dict(spec, path=spec["fmus"][kind], other_path=spec["fmus"]["fmi3" if kind == "fmi2" else "fmi2"],
                     other_unzip=spec["unzip"]["fmi3" if kind == "fmi2" else "fmi2"])
            try:
                out[kind] = fn(s, kind, s["path"], spec["unzip"][kind])
            except Exception:  # reported, and the other FMU is still tested
                out[kind] = {"exception": traceback.format_exc()}
    print(MARK + json.dumps(out), flush=True)


def _end_child():
    # A forked child ends with os._exit: the exit handlers and buffers it shares with the zygote
    # (and the zygote's pytest parent) must not run twice. The result is printed, terminate and
    # freeInstance have been checked.
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


def zygote():
    """Read one JSON spec per line from stdin; run each in a forked process with stdout/stderr
    going to spec["log"]; answer one JSON line {"exit": code} per spec."""
    import select  # noqa: F401
    import time

    import fmpy.fmi2  # noqa: F401 - the expensive imports, shared by all cases
    import fmpy.fmi3  # noqa: F401
    import libcosimpy.CosimExecution  # noqa: F401
    import mpmath  # noqa: F401
    import numpy  # noqa: F401
    import scipy.linalg  # noqa: F401
    import scipy.special  # noqa: F401

    import fracgear.tooling.fmpy_driver  # noqa: F401
    for line in sys.stdin:
        spec = json.loads(line)
        pid = os.fork()
        if pid == 0:
            fd = os.open(spec["log"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
            os.dup2(fd, 1)
            os.dup2(fd, 2)
            try:
                child_main(spec)
            except BaseException:  # noqa: BLE001
                traceback.print_exc()
            _end_child()
        deadline = time.monotonic() + spec.get("timeout", 240)
        while True:
            done, status = os.waitpid(pid, os.WNOHANG)
            if done:
                code = os.waitstatus_to_exitcode(status)
                break
            if time.monotonic() > deadline:
                os.kill(pid, 9)
                os.waitpid(pid, 0)
                code = "timeout"
                break
            time.sleep(0.005)
        print(json.dumps({"exit": code}), flush=True)


# =================================================================================================
# the parent side
# =================================================================================================
@pytest.fixture(scope="module")
def unzipped(fmu2, fmu3, tmp_path_factory):
    from fmpy import extract
    d = tmp_path_factory.mktemp("unzipped")
    return {"fmi2": str(extract(str(fmu2), str(d / "fmi2"))), "fmi3": str(extract(str(fmu3), str(d / "fmi3")))}


@pytest.fixture(scope="module")
def forker():
    proc = subprocess.Popen([sys.executable, str(Path(__file__)), "--zygote"], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True, env=ENV, cwd=str(ROOT))
    yield proc
    proc.stdin.close()
    try:
        proc.wait(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()


@pytest.fixture
def spawn(forker, fmu2, fmu3, unzipped, tmp_path):
    """spawn(spec) -> (result dict per FMI version, log text of the case's process); with
    aborts=True the case's process must die of SIGABRT instead: (None, log text)."""
    counter = iter(range(1000))

    def run(spec, timeout=240, aborts=False):
        log = tmp_path / f"case{next(counter)}.log"
        spec = dict(spec, fmus={"fmi2": str(fmu2), "fmi3": str(fmu3)}, unzip=unzipped,
                    kinds=spec.get("kinds", ["fmi2", "fmi3"]), log=str(log), timeout=timeout)
        if spec["case"] == "libcosim":
            spec["path"] = str(fmu2)
        assert forker.poll() is None, "the zygote process died"
        forker.stdin.write(json.dumps(spec) + "\n")
        forker.stdin.flush()
        answer = json.loads(forker.stdout.readline())
        text = log.read_text(errors="replace") if log.exists() else ""
        lines = [x for x in text.splitlines() if x.startswith(MARK)]
        if aborts:
            assert answer["exit"] == -6 and not lines, (answer, text[-4000:])
            return None, text
        assert answer["exit"] == 0 and lines, f"case process failed (exit {answer['exit']}):\n{text[-4000:]}"
        result = json.loads(lines[-1][len(MARK):])
        for kind, r in result.items():
            assert "exception" not in r, f"{kind}: {r['exception']}"
        return result, text          # libcosim logs to stdout
    return run


def _fmt(value):
    return repr(value)


def _range_words(name):
    from fracgear.fmi.gear import GEAR
    meta = next(v.meta for v in GEAR.variables if v.name == name)
    if name == "solver":
        return ["valid values: memory, modal, reference"]
    return [f"valid range {meta.range_text()}"]


def _no_fatal(r, kind=None):
    """Nothing Fatal (but the failed exitInitializationMode of an invalid FMI 2.0 parameter set,
    kind == "fmi2"); the instance terminates and frees cleanly."""
    fatal = [m for s, m in r["messages"] if s >= FATAL]
    if kind == "fmi2":
        fatal = [m for m in fatal if not m.startswith("Fatal py exception encountered: [exitInitializationMode]")]
    assert not fatal, r["messages"]
    assert r["terminate"] == OK and r["freed"]


def _invalid_set(kind, r) -> str:
    """Check the statuses of an invalid parameter set (FMI 2.0 Fatal from exitInitializationMode,
    then Discard; FMI 3.0 initialises, then Error) and the "cannot step" lines; its one-line reason."""
    if kind == "fmi2":
        assert r["init"] == FATAL and r["steps"] == [DISCARD, DISCARD], (kind, r)
    else:
        assert r["init"] == OK and r["steps"] == [ERROR, ERROR], (kind, r)
    errors = [m for s, m in r["messages"] if s >= ERROR]
    assert any(m.startswith("cannot step: invalid parameters:") for m in errors), (kind, errors)
    line = next((m for m in errors if m.startswith("invalid parameters:")), None)
    assert line is not None and "\n" not in line, (kind, errors)
    return line


# --- bad parameters ------------------------------------------------------------------------------
PARAMETER_CASES = {
    "J_1 negative": {"J_1": -1.0},
    "J_2 zero": {"J_2": 0.0},
    "J_3 nan": {"J_3": NAN},
    "J_4 inf": {"J_4": INF},
    "m_12 zero": {"m_12": 0.0},
    "m_34 negative": {"m_34": -2.2e-3},
    "m_12 -inf": {"m_12": -INF},
    "c_1 zero": {"c_1": 0.0},
    "c_2 negative": {"c_2": -3.45e9},
    "c_1 nan": {"c_1": NAN},
    "c_2 inf": {"c_2": INF},
    "c_alpha_1 negative": {"c_alpha_1": -1.0},
    "c_alpha_2 inf": {"c_alpha_2": INF},
    "c_alpha_1 nan": {"c_alpha_1": NAN},
    "alpha_1 below 0": {"alpha_1": -0.1},
    "alpha_2 above 1": {"alpha_2": 1.5},
    "alpha_1 nan": {"alpha_1": NAN},
    "z_1 zero": {"z_1": 0},
    "z_4 negative": {"z_4": -5},
    "pressure_angle zero": {"pressure_angle": 0.0},
    "pressure_angle pi/2": {"pressure_angle": math.pi / 2},
    "pressure_angle 2": {"pressure_angle": 2.0},
    "pressure_angle nan": {"pressure_angle": NAN},
    "solver unknown": {"solver": "euler"},
    "solver empty": {"solver": ""},
    "solver case": {"solver": "Memory"},
    "tolerance zero": {"tolerance": 0.0},
    "tolerance nan": {"tolerance": NAN},
    "tolerance large": {"tolerance": 0.5},
    "theta_mid_0 nan": {"theta_mid_0": NAN},
    "omega_in_0 inf": {"omega_in_0": INF},
    "two at once": {"J_1": -1.0, "alpha_2": 2.0},
}


@pytest.mark.parametrize("case", sorted(PARAMETER_CASES))
def test_bad_parameter_is_rejected_cleanly(case, spawn):
    values = PARAMETER_CASES[case]
    result, _ = spawn({"case": "parameters", "values": values})
    for kind, r in result.items():
        line = _invalid_set(kind, r)
        for name, value in values.items():
            for word in [name, _fmt(value), *_range_words(name)]:
                assert word in line, (kind, word, line)
        assert r["outputs_finite"]
        for name, value in values.items():      # the instance is alive: the value reads back
            got = r["readback"][name]
            assert got == value or (isinstance(value, float) and math.isnan(value) and math.isnan(got))
        _no_fatal(r, kind)


MODAL_CASES = {
    "c_alpha_1 differs": {"solver": "modal", "c_alpha_1": 1e6},
    "alpha_2 differs": {"solver": "modal", "alpha_2": 0.3},
}


@pytest.mark.parametrize("case", sorted(MODAL_CASES))
def test_modal_solver_with_non_proportional_coupling(case, spawn):
    values = MODAL_CASES[case]
    result, _ = spawn({"case": "parameters", "values": values})
    for kind, r in result.items():
        line = _invalid_set(kind, r)
        for word in ["solver = 'modal'", "proportional coupling", "alpha_1 == alpha_2",
                     "c_alpha_1/c_1 == c_alpha_2/c_2", "got alpha_1 = 0.5", "solver = 'memory'"]:
            assert word in line, (kind, word, line)
        name, value = [(k, v) for k, v in values.items() if k != "solver"][0]
        assert f"{name} = {value!r}" in line or f"{name}/c_1 = " in line
        _no_fatal(r, kind)


def test_quasi_static_start_with_non_finite_initial_torque(spawn):
    values = {"start_quasi_static": True, "tau_in": NAN}
    result, _ = spawn({"case": "parameters", "values": values})
    for kind, r in result.items():
        line = _invalid_set(kind, r)
        assert "start_quasi_static" in line and "tau_in = nan" in line
        _no_fatal(r, kind)


@pytest.mark.parametrize("values", [{"J_1": 1e-300}, {"c_1": 1e300, "c_2": 1e300}, {"m_12": 1e150, "m_34": 1e150}],
                         ids=["J_1 1e-300", "c 1e300", "m 1e150"])
def test_numerically_unusable_parameter_set_is_rejected_cleanly(spawn, values):
    """In range but beyond what float64 can simulate: rejected at initialisation or at the first
    step (error state), never a non-finite output."""
    result, _ = spawn({"case": "parameters", "values": values})
    for kind, r in result.items():
        line = next(m for s, m in r["messages"] if s >= ERROR)
        if "numerically unusable" in line:            # at initialisation
            _invalid_set(kind, r)
        else:                                         # at the first step: the error state
            assert "numerically usable range" in line, line
            assert r["init"] == OK and r["steps"] == [DISCARD if kind == "fmi2" else ERROR] * 2, (kind, r)
        assert r["outputs_finite"]
        _no_fatal(r, kind)


# --- bad inputs ----------------------------------------------------------------------------------
INPUT_CASES = {
    "tau_in nan": ("tau_in", [NAN, NAN]),
    "tau_mid inf": ("tau_mid", [INF]),
    "tau_out -inf": ("tau_out", [-INF]),
    # huge finite torques: each step either runs with finite outputs or is rejected, never inf/nan
    "tau_in huge": ("tau_in", [1e12, 1e30, 1e100, 1e200, 1e300, 1.7976931348623157e308, -1e300, 1e300]),
    "tau_out huge repeated": ("tau_out", [1e250] * 6),
}


@pytest.mark.parametrize("case", sorted(INPUT_CASES))
def test_bad_input_is_rejected_and_the_state_kept(case, spawn):
    name, bad = INPUT_CASES[case]
    result, _ = spawn({"case": "input", "input": name, "bad": bad})
    for kind, r in result.items():
        assert r["outputs_finite"], (kind, r)
        assert set(r["steps"]) <= {OK, DISCARD}, (kind, r["steps"])   # rejected steps: Discard, state kept
        if not all(math.isfinite(x) for x in bad):
            assert r["steps"] == [DISCARD] * len(bad)
            assert any(name in m or "finite" in m for s, m in r["messages"] if s >= DISCARD)
        if DISCARD in r["steps"]:
            assert r["unchanged_after_reject"]
            assert any("rejected, state unchanged" in m for s, m in r["messages"] if s == DISCARD)
        assert r["rollback_exact"], kind
        _no_fatal(r)
    huge = result["fmi2"]["steps"]
    if case == "tau_in huge":      # moderate ones run, overflowing ones are rejected
        assert huge[:3] == [OK, OK, OK] and DISCARD in huge[3:], huge


# --- calls the standard answers with Error, and bad states ----------------------------------------
CALL_CASES = ["fixed_parameter", "output", "unknown_vr", "wrong_type", "garbage_state",
              "truncated_state", "foreign_state", "tampered_state"]
CALL_WORDS = {
    "fixed_parameter": ["J_1 is a fixed parameter", "0.003 rejected", "0.001837 kept"],
    "output": ["F_mesh_1 is an output"],
    "unknown_vr": ["value reference 9999"],
    "wrong_type": ["is not a settable real variable"],
    "garbage_state": ["setFMUstate failed", "bad magic"],
    "truncated_state": ["setFMUstate failed"],
    "foreign_state": ["setFMUstate failed", "belongs to 'GearTransmission' (FMI"],
    "tampered_state": ["setFMUstate failed", "different solver or different parameters"],
}


@pytest.mark.parametrize("call", CALL_CASES)
def test_call_answered_with_error_puts_the_instance_in_the_error_state(call, spawn):
    result, _ = spawn({"case": "call", "call": call})
    for kind, r in result.items():
        assert r["call"] == OK          # pythonfmu has no error status for these calls ...
        expected = DISCARD if kind == "fmi2" else ERROR
        assert r["steps"] == [expected, expected], (kind, r)    # ... the instance refuses to step
        assert r["outputs_unchanged"]
        line = next(m for s, m in r["messages"] if s >= ERROR and "error state" in m)
        for word in CALL_WORDS[call]:
            assert word in line, (kind, word, line)
        assert r["restore_exact"] and r["reset"] == OK and r["reset_exact"], (kind, r)
        _no_fatal(r)


def test_step_from_the_wrong_communication_point_is_discarded(spawn):
    result, _ = spawn({"case": "call", "call": "time"})
    for kind, r in result.items():
        assert r["time_step"] == DISCARD
        assert r["steps"] == [OK, OK]       # the next step from the right point runs
        assert any("the FMU is at t = " in m for s, m in r["messages"] if s == DISCARD)
        assert r["restore_exact"] and r["reset_exact"]


# --- libcosim ------------------------------------------------------------------------------------
LIBCOSIM_CASES = {
    "J_1 negative": {"values": {"J_1": -1.0}, "name": "J_1"},
    "alpha_2 nan": {"values": {"alpha_2": NAN}, "name": "alpha_2"},
    "z_3 zero": {"values": {"z_3": 0}, "name": "z_3"},
    "solver unknown": {"values": {"solver": "euler"}, "name": "solver"},
    "modal non-proportional": {"values": {"solver": "modal", "c_alpha_2": 1e5}, "name": "solver"},
    "tau_in nan": {"input": "tau_in", "bad": NAN},
    "tau_out huge": {"input": "tau_out", "bad": 1e308},
}


@pytest.mark.parametrize("case", sorted(LIBCOSIM_CASES))
def test_libcosim_bad_parameter_or_input(case, spawn):
    spec = dict(LIBCOSIM_CASES[case], case="libcosim")
    if "values" in spec:
        # exitInitializationMode fails (fmi2Fatal, docs/fmu.md); libcosim does not catch the model
        # error it raises for that and the process aborts (SIGABRT), with the reason printed
        result, log = spawn(spec, aborts=True)
        line = next((x for x in log.splitlines() if x.startswith("GearTransmission (gear): invalid parameters:")), "")
        assert spec["name"] in line, log[-2000:]
        assert "Model error: Fatal py exception encountered: [exitInitializationMode]" in log
        return
    result, log = spawn(spec)
    r = result["fmi2"]
    assert r["outputs_finite"]
    assert r["healthy_step"] and r["healthy_finite"]    # the process and other executions go on
    if spec.get("bad") is not None and math.isfinite(spec["bad"]):
        assert r["step"] or r["unchanged"]          # a huge torque: runs with finite outputs or is rejected
        return
    assert r["step"] is False                       # libcosim's step() reports the failure
    assert "Fatal" not in log and "status=fatal" not in log
    assert r["good"] and r["unchanged"]


if __name__ == "__main__":
    if sys.argv[1:] == ["--zygote"]:
        zygote()
    else:
        child_main(json.loads(sys.argv[1]))
        _end_child()
