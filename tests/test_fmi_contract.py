"""The FMI error contract of docs/fmu.md, one suite over all six FMUs: the gear FMU in Python (FMI 2.0,
pythonfmu 0.7.0; FMI 3.0, pythonfmu3) and native C (FMI 2.0 and 3.0), DriveMotor and LoadMachine.

Every case runs the same calls on every FMU, in three ways:

- ``api``: in this process through fmpy's low-level API (fracgear.tooling.fmpy_driver.Instance), the
  status of each FMI call taken from fmpy's call logger (so Warning is told from OK);
- ``host``: tests/fmi_host.c, a generic C importer compiled here, in a process of its own (for the
  Python FMUs with the interpreter's libpython loaded first, as any C tool would have to);
- ``cli``: the plain ``fmpy simulate`` command (exit status, message, size of the output, rows of
  the result), for the cases a command line can express.

The contract is the same for every FMU (below, and docs/fmu.md, "Error contract"); what it leaves to each
FMU is ONE table, :data:`EXPECTED`. Where a Python FMU does not meet the contract with the pythonfmu
binary it ships, the (FMU, case) pair goes into :data:`GAPS` next to it and runs as a strict xfail (none
today: the Python FMUs carry the binaries build_fmu.py builds from pythonfmu's and pythonfmu3's sources).
"""
from __future__ import annotations

import math
import os
import selectors
import site
import subprocess
import sys
import sysconfig
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from conftest import ALL_FMUS, ALL_FMUS_BY_FILE, built_fmu

from fracgear import GearTrain

OK, WARNING, DISCARD, ERROR, FATAL = 0, 1, 2, 3, 4
HERE = Path(__file__).resolve().parent
FMPY = Path(sys.executable).with_name("fmpy")          # the `fmpy` command of this environment
H = 1e-5

# =================================================================================================
# The contract (docs/fmu.md, "Error contract"), the same for all six FMUs:
# - an invalid parameter set: exitInitializationMode returns Error with a message naming the parameter,
#   the value and the valid range; every doStep then returns Error;
# - a step the FMU cannot take (NaN/inf input, step size 0, < 0 or NaN, a step from another time than the
#   FMU's, a step too large for the model): doStep returns Error, the state unchanged (restoring a saved FMU
#   state, or correcting the input and stepping again, goes on exactly); never Discard, never a request to
#   terminate;
# - no call answers Fatal;
# - plain `fmpy simulate` exits non-zero with the message, briefly, and writes no result, or exits 0 with
#   the complete result.
# What the contract leaves to each FMU is the table EXPECTED.
# =================================================================================================
CONTRACT_STATUS = ERROR      # of exitInitializationMode (invalid set) and of every doStep that cannot be done


@dataclass(frozen=True)
class Expect:
    """What the contract leaves open, per FMU (FMI statuses OK 0, WARNING 1, DISCARD 2, ERROR 3, FATAL 4)."""
    warns_at_set: bool       # an out-of-range value set in initialisation mode is logged as a Warning at once
    bad_set: tuple           # (a set the standard answers with Error: an output, value reference 9999, a fixed
    #                          parameter after initialisation; the next doStep)


# pythonfmu cannot return Error from a setter (an exception there is Fatal): the Python FMUs answer OK,
# log the Error and refuse every doStep until a valid FMU state is restored (the error state).
PYTHON = Expect(warns_at_set=True, bad_set=(OK, CONTRACT_STATUS))
# The native FMUs refuse the set with Error (the value is not set) and step on.
NATIVE = Expect(warns_at_set=False, bad_set=(ERROR, OK))
EXPECTED = {"gear2": PYTHON, "gear3": PYTHON, "native2": NATIVE, "native3": NATIVE, "drive": PYTHON, "load": PYTHON}

# Where a Python FMU does not meet the contract with the pythonfmu binary it ships: (FMU, case) -> the reason,
# each pair run as a strict xfail (cases of the plain command line are "cli:<case>"), and by reason what such an
# FMU answers instead, by call (for tests/test_fmu_errors.py). Empty: all six FMUs meet the contract. Remove a
# pair once the binary reports what the contract says.
GAPS: dict[tuple[str, str], str] = {}
GAP_STATUS: dict[str, dict[str, int]] = {}


def gap_marks(key: str, case: str) -> list:
    """The strict xfail of a known gap of FMU `key` in `case`, else nothing."""
    reason = GAPS.get((key, case))
    return [pytest.mark.xfail(strict=True, reason=reason)] if reason else []


def expected_status(key: str, case: str, call: str) -> int:
    """The status of `call` ("exit" or "step") that fails in `case`: the contract's, or while (key, case) is
    a known gap, what the FMU answers today."""
    reason = GAPS.get((key, case))
    return GAP_STATUS[reason][call] if reason else CONTRACT_STATUS


@dataclass(frozen=True)
class Model:
    """What the cases need to know of a model: a parameter with an invalid value and its range text,
    an input with a good value, an output, a fixed parameter with another valid value; for the gear, start
    values and a step size the model cannot take (too many internal steps)."""
    bad: tuple[str, float, str]
    input: tuple[str, float]
    output: str
    fixed: tuple[str, float]
    others: dict = field(default_factory=dict)    # further inputs of a run
    too_large: tuple[dict, float] | None = None


# a stiffness wave with the pinion at 1000 rad/s needs 2^18 internal steps in 1 s (at most 2^16 are taken)
SPIN = dict(zip(("omega_in_0", "omega_mid_0", "omega_out_0"), (1000.0 * GearTrain().rigid_mode).tolist()))
GEAR = Model(("alpha_1", 1.5, "valid range [0, 1]"), ("tau_in", 100.0), "F_mesh_1", ("c_1", 1e9), {"tau_out": -258.4},
             too_large=({"stiffness_ratio_1": 1.5, **SPIN}, 1.0))
MODELS = {"gear2": GEAR, "gear3": GEAR, "native2": GEAR, "native3": GEAR,
          "drive": Model(("s_breakdown", 2.0, "valid range (0, 1]"), ("omega", 100.0), "tau", ("K_p", 3.0)),
          "load": Model(("T_mean", -1.0, "valid range [0, inf) N.m"), ("omega", 20.0), "tau", ("T_mean", 10.0))}
assert set(MODELS) == set(EXPECTED) == set(ALL_FMUS) and {k for k, _ in GAPS} <= set(EXPECTED)


# =================================================================================================
# A case is a list of calls (Op) on one instance after the other; an engine runs them on an FMU and
# returns one Done per call. Where a case checks that nothing was corrupted it ends with a reference
# run (a fresh instance given the same good calls), whose outputs must be equal bit for bit.
# =================================================================================================
@dataclass(frozen=True)
class Op:
    kind: str                 # instantiate enter exit set set_vr get outputs step step_back getstate setstate
    args: tuple = ()          # freestate serialize deserialize reset terminate free
    tag: str | None = None    # the calls a case looks at


@dataclass
class Done:
    op: Op
    status: int
    values: list = field(default_factory=list)
    messages: list = field(default_factory=list)     # (status, text) logged during the call
    terminated: bool = False                          # doStep: the FMU asks to end the simulation


def _op(kind, *args, tag=None):
    return Op(kind, args, tag)


def initialised(m: Model, tag="init") -> list[Op]:
    """Instantiate (logging on) and initialise with the model's good input values."""
    values = {m.input[0]: m.input[1], **m.others}
    return [_op("instantiate"), _op("enter"), *[_op("set", k, v) for k, v in values.items()], _op("exit", tag=tag)]


def steps(n, tag):
    return [_op("step", H, tag=f"{tag}{k}") for k in range(n)]


def reference(m: Model, n: int) -> list[Op]:
    """A fresh instance, n good steps: the outputs tagged "reference"."""
    return [*initialised(m, tag="ref_init"), *steps(n, "ref"), _op("outputs", tag="reference"), _op("terminate"),
            _op("free")]


def case_default(m):
    return [*initialised(m), *steps(10, "step"), _op("outputs", tag="out"), _op("terminate", tag="terminate"),
            _op("free")]


def case_invalid_parameter(m):
    name, value, _ = m.bad
    return [_op("instantiate"), _op("enter"), _op("set", name, value, tag="set"), _op("exit", tag="init"),
            _op("step", H, tag="step0"), _op("step", H, tag="step1"), _op("get", name, tag="readback"),
            _op("outputs", tag="out"), _op("terminate", tag="terminate"), _op("free")]


def case_invalid_input(m, bad):
    """A bad input refused twice, and the two ways on: restoring the state saved before (what FMI asks after
    Error), and correcting the input and stepping again."""
    name, good = m.input
    return [*initialised(m), *steps(3, "good"), _op("getstate"), _op("set", name, bad, tag="set"),
            _op("step", H, tag="bad"), _op("setstate", tag="restore"), _op("step", H, tag="recover"),
            _op("set", name, bad), _op("step", H, tag="bad_again"), _op("set", name, good),
            _op("step", H, tag="recover_again"), _op("outputs", tag="out"), _op("terminate"), _op("free"),
            *reference(m, 5)]


def case_step_size(m):
    return [*initialised(m), *steps(3, "good"), _op("outputs", tag="before"), _op("step", 0.0, tag="zero"),
            _op("step", -H, tag="negative"), _op("step", math.nan, tag="nan"), _op("step_back", H, tag="wrong_time"),
            _op("outputs", tag="after"), _op("step", H, tag="recover"), _op("outputs", tag="out"), _op("terminate"),
            _op("free"), *reference(m, 4)]


def case_too_large_step(m):
    """A step the model cannot take at that size (the gear: a stiffness wave at speed), then a short one."""
    values, h = m.too_large
    start = [_op("instantiate"), _op("enter"), *[_op("set", k, v) for k, v in values.items()]]
    return [*start, _op("exit"), _op("outputs", tag="before"), _op("step", h, tag="big"), _op("outputs", tag="after"),
            _op("step", H, tag="recover"), _op("outputs", tag="out"), _op("terminate"), _op("free"),
            *start, _op("exit"), _op("step", H), _op("outputs", tag="reference"), _op("terminate"), _op("free")]


def _error_state(m, bad: Op):
    """A bad call after three steps, a step, then the way out: restore the state saved before it."""
    return [*initialised(m), *steps(3, "good"), _op("getstate"), bad, _op("step", H, tag="step"),
            _op("setstate", tag="restore"), _op("step", H, tag="recover"), _op("outputs", tag="out"),
            _op("terminate"), _op("free"), *reference(m, 4)]


def case_set_output(m):
    return _error_state(m, _op("set", m.output, 1.0, tag="set"))


def case_unknown_vr(m):
    return _error_state(m, _op("set_vr", 9999, 1.0, tag="set"))


def case_fixed_parameter(m):
    return _error_state(m, _op("set", *m.fixed, tag="set"))


def case_state(m):
    """Get, set, serialise and deserialise (into a fresh instance with default start values): the
    continued run repeats bit for bit."""
    return [*initialised(m), *steps(3, "a"), _op("getstate", tag="get"), *steps(4, "b"), _op("outputs", tag="first"),
            _op("setstate", tag="set"), *steps(4, "c"), _op("outputs", tag="again"),
            _op("serialize", tag="serialize"), _op("freestate", tag="freestate"), _op("terminate"), _op("free"),
            _op("instantiate"), _op("enter"), _op("exit"), _op("deserialize", tag="deserialize"),
            _op("setstate", tag="set_fresh"), *steps(4, "d"), _op("outputs", tag="fresh"), _op("terminate"),
            _op("free")]


def case_reset(m):
    again = initialised(m, tag="init_again")[1:]
    return [*initialised(m), *steps(5, "a"), _op("outputs", tag="first"), _op("reset", tag="reset"), *again,
            *steps(5, "b"), _op("outputs", tag="again"), _op("terminate"), _op("free")]


CASES = {"default": case_default, "invalid_parameter": case_invalid_parameter,
         "nan_input": lambda m: case_invalid_input(m, math.nan), "inf_input": lambda m: case_invalid_input(m, math.inf),
         "-inf_input": lambda m: case_invalid_input(m, -math.inf), "step_size": case_step_size,
         "set_output": case_set_output, "unknown_vr": case_unknown_vr, "fixed_parameter": case_fixed_parameter,
         "state": case_state, "reset": case_reset, "too_large_step": case_too_large_step}


def cases_of(key: str) -> list[str]:
    """The cases that apply to FMU `key` (a step too large for the model: the gear only)."""
    return [c for c in CASES if c != "too_large_step" or MODELS[key].too_large]


# =================================================================================================
# the engines
# =================================================================================================
STATUS_NAMES = {"OK": OK, "WARNING": WARNING, "DISCARD": DISCARD, "ERROR": ERROR, "FATAL": FATAL, "PENDING": 5}


class ApiEngine:
    """The calls through fmpy in this process; the status of every FMI call from fmpy's call logger
    (fmpy raises for Discard and worse and says nothing of a Warning)."""

    def __init__(self, path: Path):
        self.path = path

    def run(self, ops: list[Op]) -> list[Done]:
        from fmpy.fmi1 import FMICallException
        from fmpy.fmi2 import fmi2Terminated

        from fracgear.tooling.fmpy_driver import Instance
        g, out, calls = None, [], []
        t = state_t = blob_t = 0.0               # the communication point; that of the state, of the bytes
        state, blob = None, b""
        try:
            for op in ops:
                calls.clear()
                n_messages = len(g.messages) if g else 0
                done = Done(op, OK)
                try:
                    if op.kind == "instantiate":
                        g, t, n_messages = Instance(self.path, logging=True, name="contract"), 0.0, 0
                        g.fmu.fmiCallLogger = calls.append
                    elif op.kind == "enter":
                        if g.fmi3:
                            g.fmu.enterInitializationMode(startTime=0.0)
                        else:
                            g.fmu.setupExperiment(startTime=0.0)
                            g.fmu.enterInitializationMode()
                    elif op.kind == "exit":
                        g.fmu.exitInitializationMode()
                    elif op.kind == "set":
                        g.set(**{op.args[0]: op.args[1]})
                    elif op.kind == "set_vr":
                        (g.fmu.setFloat64 if g.fmi3 else g.fmu.setReal)([op.args[0]], [op.args[1]])
                    elif op.kind == "get":
                        done.values = [g.get(op.args[0])]
                    elif op.kind == "outputs":
                        done.values = list((g.fmu.getFloat64 if g.fmi3 else g.fmu.getReal)(real_outputs(g.md)))
                    elif op.kind in ("step", "step_back"):
                        h = op.args[0]
                        at = t - h if op.kind == "step_back" else t
                        try:
                            r = g.fmu.doStep(at, h)
                            done.terminated = bool(g.fmi3 and r[1])
                            if op.kind == "step":
                                t += h
                        except FMICallException as e:
                            done.status = int(e.status)
                            if not g.fmi3 and e.status == DISCARD:       # what an FMI 2.0 importer asks next
                                done.terminated = bool(g.fmu.getBooleanStatus(fmi2Terminated))
                                del calls[1:]
                    elif op.kind == "getstate":
                        state, state_t = g.fmu.getFMUState(), t
                    elif op.kind == "setstate":
                        g.fmu.setFMUState(state)
                        t = state_t
                    elif op.kind == "freestate":
                        g.fmu.freeFMUState(state)
                        state = None
                    elif op.kind == "serialize":
                        blob, blob_t = g.fmu.serializeFMUState(state), state_t
                        done.values = [len(blob)]
                    elif op.kind == "deserialize":
                        state, state_t = g.deserialize(blob), blob_t
                    elif op.kind == "reset":
                        g.fmu.reset()
                        t = 0.0
                    elif op.kind == "terminate":
                        g.fmu.terminate()
                    elif op.kind == "free":
                        g._open = False
                        g.fmu.freeInstance()
                    else:
                        raise ValueError(op.kind)
                except FMICallException as e:
                    done.status = int(e.status)
                statuses = [STATUS_NAMES[c.rsplit("-> ", 1)[1]] for c in calls if "-> " in c]
                done.status = max([done.status, *statuses])
                done.messages = list(g.messages[n_messages:]) if g else []
                out.append(done)
        finally:
            if g is not None and g._open:
                g._open = False
                g.fmu.freeInstance()
        return out


def real_outputs(md) -> list[int]:
    return [v.valueReference for v in md.modelVariables if v.causality == "output" and v.type in ("Real", "Float64")]


HOST_TYPES = {"Real": "real", "Float64": "real", "Integer": "int", "Int32": "int", "Boolean": "bool",
              "String": "string"}


class HostEngine:
    """The calls through tests/fmi_host.c in a process of its own (empty environment but for what the
    binary needs)."""

    def __init__(self, exe: Path, path: Path, unpacked: Path):
        from fmpy import read_model_description

        from fracgear.tooling.native_build import HOST
        self.exe, self.path, self.dir = exe, path, unpacked
        self.md = md = read_model_description(str(unpacked))
        self.version = md.fmiVersion[0]
        self.variables = {v.name: v for v in md.modelVariables}
        ident = md.coSimulation.modelIdentifier
        folder = HOST.fmi2 if self.version == "2" else HOST.fmi3     # this machine's binary folder
        self.binary = unpacked / "binaries" / folder / f"{ident}{HOST.suffix}"
        self.env = {"FMI_HOST_TOKEN": md.guid if self.version == "2" else md.instantiationToken}
        self.preload = []
        if md.coSimulation.needsExecutionTool:          # pythonfmu: the interpreter of this environment
            resources = unpacked / "resources"
            self.env["FMI_HOST_RESOURCES"] = resources.as_uri() if self.version == "2" else f"{resources}/"
            self.env.update(PYTHONHOME=sys.base_prefix, PYTHONPATH=os.pathsep.join(site.getsitepackages()),
                            OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
            self.preload = [libpython()]

    def kind(self, name: str) -> str:
        return HOST_TYPES[self.variables[name].type]

    def line(self, op: Op) -> str:
        if op.kind == "instantiate":
            return "instantiate contract 1"
        if op.kind in ("set", "get"):
            v = self.variables[op.args[0]]
            kind = HOST_TYPES[v.type]
            if op.kind == "get":
                return f"get {kind} {v.valueReference}"
            value = op.args[1]
            text = (str(int(value)) if kind in ("int", "bool") else repr(float(value)) if kind == "real" else value)
            return f"set {kind} {v.valueReference} {text}"
        if op.kind == "set_vr":
            return f"set real {op.args[0]} {op.args[1]!r}"
        if op.kind == "outputs":
            return "get real " + " ".join(map(str, real_outputs(self.md)))
        if op.kind == "step":
            return f"step {op.args[0]!r}"
        if op.kind == "step_back":          # doStep from one step before the FMU's time
            return f"step_back {op.args[0]!r}"
        return op.kind

    def run_cases(self, cases: dict[str, list[Op]]) -> dict[str, list[Done]]:
        """Several cases one after the other in one process (each frees its instances): one start of
        the process (for a Python FMU: of the interpreter with numpy and scipy) for all."""
        run = self.run([op for ops in cases.values() for op in ops])
        out, k = {}, 0
        for name, ops in cases.items():
            out[name], k = run[k:k + len(ops)], k + len(ops)
        return out

    def run(self, ops: list[Op], timeout=300) -> list[Done]:
        script = "".join(self.line(op) + "\n" for op in ops)
        proc = subprocess.run([str(self.exe), self.version, str(self.binary), *self.preload], input=script,
                              capture_output=True, text=True, env=self.env, timeout=timeout)
        assert proc.returncode == 0, f"fmi_host exit {proc.returncode}\n{proc.stdout[-3000:]}{proc.stderr[-3000:]}"
        out, messages = [], []
        results = iter(ops)
        for line in proc.stdout.splitlines():
            if line.startswith("log "):
                _, status, _, text = line.split(" ", 3)
                messages.append((int(status), text))
            elif line.startswith("= "):
                words = line.split()
                op = next(results)
                assert words[1] == self.line(op).split()[0], (words, op)
                done = Done(op, int(words[2]), messages=messages)
                messages = []
                rest = words[3:]
                if op.kind in ("step", "step_back"):
                    done.terminated = rest == ["terminated=1"]
                elif op.kind == "outputs" or (op.kind == "get" and self.kind(op.args[0]) == "real"):
                    done.values = [float(x) for x in rest]
                elif op.kind == "get":
                    done.values = rest
                elif op.kind == "serialize" and rest:
                    done.values = [int(rest[0])]
                out.append(done)
        assert len(out) == len(ops), proc.stdout[-3000:] + proc.stderr[-3000:]
        return out


def libpython() -> str:
    lib = Path(sysconfig.get_config_var("LIBDIR") or "") / (sysconfig.get_config_var("LDLIBRARY") or "")
    return str(lib)


# =================================================================================================
# fixtures
# =================================================================================================
@pytest.fixture(scope="session")
def fmi_host(tmp_path_factory) -> Path:
    """tests/fmi_host.c compiled with the system cc and the FMI headers fmpy ships."""
    from fracgear.tooling.native_build import fmi_headers
    exe = tmp_path_factory.mktemp("fmi_host") / "fmi_host"
    proc = subprocess.run(["cc", "-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror", "-O1", "-isystem",
                           str(fmi_headers()), str(HERE / "fmi_host.c"), "-ldl", "-o", str(exe)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return exe


@pytest.fixture(scope="session")
def unpacked(fmu_dir, tmp_path_factory):
    """unpacked(path) -> the FMU's folder, extracted once per session."""
    cache = {}

    def get(path: Path) -> Path:
        if path not in cache:
            d = tmp_path_factory.mktemp(path.stem)
            with zipfile.ZipFile(path) as z:
                z.extractall(d)
            cache[path] = d
        return cache[path]
    return get


@pytest.fixture(scope="session")
def host_runs(fmi_host, unpacked):
    """host_runs(path) -> {case: the calls' results}: every case on the FMU through the C host, all
    in one process (started once per FMU and test process)."""
    cache = {}

    def get(path: Path) -> dict:
        if path not in cache:
            host = HostEngine(fmi_host, path, unpacked(path))
            if host.preload and not Path(host.preload[0]).is_file():
                pytest.skip("this Python has no shared libpython: a C host cannot load a pythonfmu binary")
            key = ALL_FMUS_BY_FILE[path.name]
            cache[path] = host.run_cases({case: CASES[case](MODELS[key]) for case in cases_of(key)})
        return cache[path]
    return get


# =================================================================================================
# the checks of each case: the contract, and what EXPECTED leaves to each FMU
# =================================================================================================
def tagged(run: list[Done]) -> dict[str, Done]:
    return {d.op.tag: d for d in run if d.op.tag}


def logged(done: Done, level=ERROR) -> list[str]:
    return [text for s, text in done.messages if s >= level]


def check_untagged_calls_ok(run):
    """Every call a case does not look at (instantiate, the good sets and steps, terminate of a
    healthy instance, free) succeeds, and no call of the case answers or logs Fatal."""
    bad = [(d.op, d.status, d.messages) for d in run if d.op.tag is None and d.status > WARNING]
    assert not bad, bad
    fatal = [(d.op, d.status, d.messages) for d in run if d.status >= FATAL or any(s >= FATAL for s, _ in d.messages)]
    assert not fatal, fatal


def check_refused(done: Done, *words):
    """A doStep refused by the contract: Error, no request to terminate, one message saying why."""
    assert (done.status, done.terminated) == (CONTRACT_STATUS, False), (done.op, done.status, done.terminated)
    text = logged(done, DISCARD)
    assert len(text) == 1 and "rejected, state unchanged" in text[0] and all(w in text[0] for w in words), text


def check_default(key, m, run):
    assert all(d.status == OK for d in run), [(d.op, d.status) for d in run if d.status != OK]
    t = tagged(run)
    assert not any(d.terminated for d in run)
    assert t["out"].values and all(math.isfinite(x) for x in t["out"].values), t["out"].values
    assert not [msg for d in run for msg in logged(d, WARNING)]


def check_invalid_parameter(key, m, run):
    t = tagged(run)
    name, value, range_text = m.bad
    assert (t["init"].status, t["step0"].status, t["step1"].status) == (CONTRACT_STATUS,) * 3
    assert t["set"].status == OK
    warned = [x for x in logged(t["set"], WARNING) if f"{name} = {value!r} is out of range; {range_text}" in x]
    assert bool(warned) == EXPECTED[key].warns_at_set, t["set"].messages
    line = f"invalid parameters: {name} = {value!r} is out of range; {range_text}"
    assert line in logged(t["init"]), t["init"].messages
    for step in ("step0", "step1"):
        assert f"cannot step: {line}" in logged(t[step]) and not t[step].terminated, t[step].messages
    # the instance stays alive: the value reads back, outputs are readable, it terminates cleanly
    assert t["readback"].status == OK and t["readback"].values == [value]
    assert t["out"].status == OK and all(math.isfinite(x) for x in t["out"].values)
    assert t["terminate"].status == OK
    check_untagged_calls_ok(run)


def check_invalid_input(key, m, run):
    t = tagged(run)
    name = m.input[0]
    assert t["set"].status == OK
    for bad in ("bad", "bad_again"):
        check_refused(t[bad], name, "finite")
    assert (t["restore"].status, t["recover"].status, t["recover_again"].status) == (OK, OK, OK)
    assert t["out"].values == t["reference"].values          # the refused steps changed nothing
    check_untagged_calls_ok(run)


def check_step_size(key, m, run):
    t = tagged(run)
    for c in ("zero", "negative", "nan", "wrong_time"):
        check_refused(t[c], "the FMU is at t = " if c == "wrong_time" else "step size h = ")
    assert t["after"].values == t["before"].values
    assert t["recover"].status == OK and t["out"].values == t["reference"].values
    check_untagged_calls_ok(run)


def check_too_large_step(key, m, run):
    t = tagged(run)
    check_refused(t["big"], "internal steps")
    assert t["after"].values == t["before"].values
    assert t["recover"].status == OK and t["out"].values == t["reference"].values
    check_untagged_calls_ok(run)


def _check_error_state(key, m, run, words):
    t = tagged(run)
    assert (t["set"].status, t["step"].status) == EXPECTED[key].bad_set
    text = logged(t["set"])
    assert len(text) == 1 and all(w in text[0] for w in words), t["set"].messages
    if t["step"].status != OK:                  # the error state: the step says why it refuses
        assert any(text[0].split(";")[0] in x for x in logged(t["step"])), t["step"].messages
        assert not t["step"].terminated
    # the way out: restore a state saved before the bad call; the run goes on exactly
    assert t["restore"].status == OK and t["recover"].status == OK
    assert t["out"].values == t["reference"].values
    check_untagged_calls_ok(run)


def check_set_output(key, m, run):
    _check_error_state(key, m, run, [m.output, "output"])


def check_unknown_vr(key, m, run):
    _check_error_state(key, m, run, ["value reference 9999"])


def check_fixed_parameter(key, m, run):
    _check_error_state(key, m, run, [m.fixed[0]])


def check_state(key, m, run):
    assert all(d.status == OK for d in run), [(d.op, d.status, d.messages) for d in run if d.status != OK]
    t = tagged(run)
    assert t["serialize"].values[0] > 0
    assert t["first"].values == t["again"].values == t["fresh"].values
    assert all(math.isfinite(x) for x in t["first"].values)


def check_reset(key, m, run):
    assert all(d.status == OK for d in run), [(d.op, d.status, d.messages) for d in run if d.status != OK]
    t = tagged(run)
    assert t["first"].values == t["again"].values and all(math.isfinite(x) for x in t["first"].values)


CHECKS = {"default": check_default, "invalid_parameter": check_invalid_parameter, "nan_input": check_invalid_input,
          "inf_input": check_invalid_input, "-inf_input": check_invalid_input, "step_size": check_step_size,
          "set_output": check_set_output, "unknown_vr": check_unknown_vr, "fixed_parameter": check_fixed_parameter,
          "state": check_state, "reset": check_reset, "too_large_step": check_too_large_step}
assert set(CHECKS) == set(CASES)


# =================================================================================================
# the tests
# =================================================================================================
FMI_CALLS = [pytest.param(key, case, marks=gap_marks(key, case), id=f"{key}-{case}")
             for key in ALL_FMUS for case in cases_of(key)]


@pytest.mark.parametrize("key, case", FMI_CALLS)
@pytest.mark.parametrize("way", ["api", "host"])
def test_fmi_calls(fmu_dir, way, key, case, host_runs):
    """Each case on each FMU through fmpy (api) and through the C host (host): the contract's statuses,
    what EXPECTED leaves to the FMU, the messages, and nothing corrupted."""
    path = built_fmu(fmu_dir, ALL_FMUS[key])
    m = MODELS[key]
    run = ApiEngine(path).run(CASES[case](m)) if way == "api" else host_runs(path)[case]
    CHECKS[case](key, m, run)
    if case == "default" and way == "host":       # the same numbers through both importers
        api = tagged(ApiEngine(path).run(CASES[case](m)))
        assert tagged(run)["out"].values == api["out"].values


LOG_CAP = 200_000        # bytes of output after which a run of `fmpy simulate` is stopped (a flood, not a report)
CLI_TIMEOUT = 120        # s: every case ends within seconds (at most ~5 s measured); a hang is stopped here


def run_capped(cmd: list[str], cwd: Path, timeout: float = CLI_TIMEOUT, cap: int = LOG_CAP,
               env: dict | None = None) -> tuple[int | str, str]:
    """Run `cmd` (environment: this one, BLAS on one thread, and `env`) with stdout and stderr in one pipe:
    (exit status, or "timeout" / "flood" when it had to be killed, the output, at most about `cap` bytes)."""
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", **(env or {})}
    out, deadline = bytearray(), time.monotonic() + timeout
    with subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, cwd=cwd, env=env) as proc:
        with selectors.DefaultSelector() as sel:
            sel.register(proc.stdout, selectors.EVENT_READ)
            while len(out) <= cap and time.monotonic() < deadline:
                if sel.select(timeout=max(0.0, deadline - time.monotonic())):
                    chunk = os.read(proc.stdout.fileno(), 65536)
                    if not chunk:
                        break
                    out += chunk
        status: int | str = "flood"
        if len(out) <= cap:
            try:
                status = proc.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                status = "timeout"
        if isinstance(status, str):
            proc.kill()
            proc.wait()
    return status, out.decode(errors="replace")


def test_run_capped_stops_a_flood_and_a_hang(tmp_path):
    """The guard of the command-line cases: a process printing without end is stopped at the cap, one that
    hangs at the timeout, and a normal one gives its exit status and output."""
    t0 = time.monotonic()
    status, text = run_capped([sys.executable, "-c", "while True: print('x' * 999)"], tmp_path, timeout=60)
    assert status == "flood" and LOG_CAP < len(text) < LOG_CAP + 70_000 and time.monotonic() - t0 < 30
    t0 = time.monotonic()
    status, _ = run_capped([sys.executable, "-c", "import time; time.sleep(60)"], tmp_path, timeout=1)
    assert status == "timeout" and time.monotonic() - t0 < 30
    assert run_capped([sys.executable, "-c", "print('done'); raise SystemExit(3)"], tmp_path) == (3, "done\n")


def _default_rows(md) -> int:
    """Rows of fmpy's result for the DefaultExperiment (fmpy doubles the step until at most 1000 steps)."""
    ex = md.defaultExperiment
    start, stop, step = float(ex.startTime or 0.0), float(ex.stopTime), float(ex.stepSize)
    while (stop - start) / step > 1000:
        step *= 2
    return round((stop - start) / step) + 1


# a stiffness wave with backlash: the command of docs/fmu.md completes with the train at rest (no torque) and
# is refused at its first step of 0.1 s once the pinion runs fast (100 N.m: 2^17 internal steps needed)
WAVE = ["backlash_1", "20e-6", "stiffness_ratio_1", "1.5"]
WAVE_RUN = ["--stop-time", "1", "--output-interval", "0.1"]
# case: (what it gives, the gear FMUs only); "complete": exit 0 with the whole result, else the call that fails
CLI_CASES = {"default": ("complete", False), "invalid_parameter": ("exit", False), "inf_input": ("step", False),
             "nan_row": ("step", False), "zero_step": ("step", False), "negative_step": ("step", False),
             "wave_at_rest": ("complete", True), "too_large_step": ("step", True)}


def _cli_args(case: str, m: Model, md, tmp_path: Path) -> list[str]:
    if case == "invalid_parameter":
        return ["--start-values", m.bad[0], repr(m.bad[1])]
    if case == "inf_input":
        return ["--start-values", m.input[0], "inf"]
    if case == "nan_row":            # an input file with a NaN a tenth into the default experiment
        stop = float(md.defaultExperiment.stopTime)
        names, good = [m.input[0], *m.others], [m.input[1], *m.others.values()]
        rows = [[0.0, *good], [stop / 10, math.nan, *good[1:]], [stop, *good]]
        (tmp_path / "input.csv").write_text("\n".join(",".join(map(str, r)) for r in [["time", *names], *rows]))
        return ["--input-file", "input.csv"]
    if case == "zero_step":
        return ["--output-interval", "0"]
    if case == "negative_step":
        return ["--output-interval=-1e-05"]
    if case == "wave_at_rest":
        return ["--start-values", *WAVE, *WAVE_RUN]
    if case == "too_large_step":
        return ["--start-values", *WAVE, m.input[0], repr(m.input[1]), *WAVE_RUN]
    assert case == "default", case
    return []


CLI_WORDS = {"inf_input": ["finite"], "nan_row": ["finite"], "zero_step": ["step size h = 0.0"],
             "negative_step": ["step size h = -1e-05"], "too_large_step": ["internal steps"]}
CLI_RUNS = [pytest.param(key, case, marks=gap_marks(key, f"cli:{case}"), id=f"{key}-{case}")
            for key in ALL_FMUS for case, (_, gear_only) in CLI_CASES.items() if not gear_only or MODELS[key].too_large]


@pytest.mark.parametrize("key, case", CLI_RUNS)
def test_fmpy_simulate(fmu_dir, key, case, tmp_path):
    """The plain `fmpy simulate` command: it exits 0 with the complete result, or exits 1 with the message
    (and which FMI call failed with Error) and no result file; it prints little and ends in seconds."""
    from fmpy import read_model_description
    path = built_fmu(fmu_dir, ALL_FMUS[key])
    m, md = MODELS[key], read_model_description(str(path))
    version, gives = md.fmiVersion[0], CLI_CASES[case][0]
    out = tmp_path / "result.csv"
    cmd = [str(FMPY), "simulate", str(path), "--output-file", str(out), *_cli_args(case, m, md, tmp_path)]
    status, text = run_capped(cmd, tmp_path)
    assert len(text) < 10_000, (status, text[:3000])                 # a report, not a flood
    if gives == "complete":
        assert status == 0, text
        data = np.genfromtxt(out, delimiter=",", names=True)
        stop = float(md.defaultExperiment.stopTime) if case == "default" else 1.0
        rows = _default_rows(md) if case == "default" else 11
        assert len(data) == rows and data["time"][-1] == pytest.approx(stop, rel=1e-12)
        assert all(np.isfinite(data[k]).all() for k in data.dtype.names)
        return
    failing = "ExitInitializationMode" if gives == "exit" else "DoStep"
    assert status == 1 and not out.exists(), (status, text)
    assert f"fmi{version}{failing} failed with status {CONTRACT_STATUS} (error)" in text, text
    if case == "invalid_parameter":
        name, value, range_text = m.bad
        assert f"invalid parameters: {name} = {value!r} is out of range; {range_text}" in text, text
        return
    lines = [x for x in text.splitlines() if "rejected, state unchanged" in x]
    assert lines and all(w in lines[0] for w in CLI_WORDS[case]), text
    if case in ("inf_input", "nan_row"):
        assert m.input[0] in lines[0], text
