"""libcosim (Open Simulation Platform, FMI 2.0) against bad parameters and bad inputs of the Python
gear FMU, every case in a separate process: libcosim does not catch the error a slave raises in
initialisation, and the process aborts (SIGABRT) after printing the reason.

The processes are forked from a "zygote" that has imported numpy, scipy, fmpy and libcosimpy
once (a fresh interpreter per case costs ~2 s): each case's process loads the FMU itself (and so
the fracgear copy bundled in it), runs the case and exits; the zygote reports its exit status.
Each child prints one JSON line with what it saw and must exit normally (or, with an invalid
parameter set, die of SIGABRT). The error contract through fmpy and a C host, for every FMU, is
tests/test_fmi_contract.py.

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
ENV = {**os.environ, **{v: os.environ.get(v, "1") for v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS",
                                                               "MKL_NUM_THREADS")}}
NAN = math.nan


# =================================================================================================
# the child side
# =================================================================================================
def _finite(values) -> bool:
    return all(math.isfinite(float(x)) for x in values)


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
    try:
        out = {"fmi2": child_libcosim(spec)}
    except Exception:  # reported by the parent
        out = {"fmi2": {"exception": traceback.format_exc()}}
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
    import time

    # the expensive imports, once: every forked case process inherits them
    import fmpy.fmi2
    import fmpy.fmi3  # noqa: F401
    import libcosimpy.CosimExecution  # noqa: F401
    import mpmath  # noqa: F401
    import numpy  # noqa: F401
    import scipy.linalg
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
            except BaseException:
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
def spawn(forker, fmu2, tmp_path):
    """spawn(spec) -> (result dict, log text of the case's process); with aborts=True the case's
    process must die of SIGABRT instead: (None, log text)."""
    counter = iter(range(1000))

    def run(spec, timeout=240, aborts=False):
        log = tmp_path / f"case{next(counter)}.log"
        spec = dict(spec, path=str(fmu2), log=str(log), timeout=timeout)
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
        # exitInitializationMode fails (fmi2Error, docs/fmu.md) with the reason in the FMI log; libcosim
        # does not catch the model error it raises for that and the process aborts (SIGABRT)
        result, log = spawn(spec, aborts=True)
        line = next((x for x in log.splitlines() if "[FMI status=error" in x and "invalid parameters:" in x), "")
        assert spec["name"] in line, log[-2000:]
        assert "Model error: " in log and "fatal" not in log.lower()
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
