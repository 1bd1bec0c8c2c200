"""Fixtures for the FMU tests (tests/test_fmu*.py).

The FMUs are built once per test run with ``build_fmu.py --no-validate`` (the validators have
their own tests): the gear FMUs, the companion machine FMUs and the drive-gear-load system files
(tests/test_cosim*.py). Under pytest-xdist all workers share one build (a file lock in the common
temporary directory, keyed by the run id). Set FRACGEAR_FMU_DIR to a folder holding
GearTransmission.fmu and GearTransmission_fmi3.fmu (and, for the co-simulation tests,
DriveMotor.fmu, LoadMachine.fmu, DriveGearLoad.ssp, OspSystemStructure.xml: `make fmus` puts all
of them into dist/) to test prebuilt files instead.
"""
from __future__ import annotations

import contextlib
import itertools
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FMU_FILES = {"fmi2": "GearTransmission.fmu", "fmi3": "GearTransmission_fmi3.fmu"}
MACHINE_FILES = {"drive": "DriveMotor.fmu", "load": "LoadMachine.fmu"}
SYSTEM_FILES = {"ssp": "DriveGearLoad.ssp", "osp": "OspSystemStructure.xml"}
BUILT_FILES = (*FMU_FILES.values(), *MACHINE_FILES.values(), *SYSTEM_FILES.values())


@contextlib.contextmanager
def _exclusive(lock_path: Path):
    try:
        import fcntl
    except ImportError:  # no fcntl (Windows): workers build in turn is not guaranteed; fine for CI on Linux
        yield
        return
    with open(lock_path, "a+") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _build(dest: Path) -> None:
    proc = subprocess.run([sys.executable, str(ROOT / "build_fmu.py"), "--dest", str(dest), "--no-validate"],
                          capture_output=True, text=True, cwd=ROOT)
    if proc.returncode != 0 or not all((dest / f).exists() for f in BUILT_FILES):
        pytest.fail(f"build_fmu.py failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}", pytrace=False)
    (dest / ".complete").touch()


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory) -> Path:
    """Folder with both freshly built FMUs (built once per test run)."""
    prebuilt = os.environ.get("FRACGEAR_FMU_DIR")
    if prebuilt:
        return Path(prebuilt).resolve()
    run_id = os.environ.get("PYTEST_XDIST_TESTRUNUID")
    if not run_id:   # plain pytest: one session, one build
        dest = tmp_path_factory.mktemp("fmus")
        _build(dest)
        return dest
    shared = tmp_path_factory.getbasetemp().parent / f"fmus-{run_id}"
    with _exclusive(shared.parent / f"fmus-{run_id}.lock"):
        if not (shared / ".complete").exists():
            shared.mkdir(exist_ok=True)
            _build(shared)
    return shared


@pytest.fixture(scope="session")
def fmu2(fmu_dir) -> Path:
    return fmu_dir / FMU_FILES["fmi2"]


@pytest.fixture(scope="session")
def fmu3(fmu_dir) -> Path:
    return fmu_dir / FMU_FILES["fmi3"]


def _built(fmu_dir: Path, name: str) -> Path:
    path = fmu_dir / name
    if not path.exists():
        pytest.fail(f"{path} does not exist (FRACGEAR_FMU_DIR={os.environ.get('FRACGEAR_FMU_DIR')!r} must hold "
                    f"all of {', '.join(BUILT_FILES)}; `make fmus` builds them into dist/)", pytrace=False)
    return path


@pytest.fixture(scope="session")
def drive_fmu(fmu_dir) -> Path:
    return _built(fmu_dir, MACHINE_FILES["drive"])


@pytest.fixture(scope="session")
def load_fmu(fmu_dir) -> Path:
    return _built(fmu_dir, MACHINE_FILES["load"])


@pytest.fixture(scope="session", params=sorted(MACHINE_FILES))
def machine_fmu(request, fmu_dir) -> Path:
    """Each companion FMU in turn."""
    return _built(fmu_dir, MACHINE_FILES[request.param])


@pytest.fixture(scope="session")
def ssp_file(fmu_dir) -> Path:
    return _built(fmu_dir, SYSTEM_FILES["ssp"])


@pytest.fixture(scope="session")
def osp_file(fmu_dir) -> Path:
    return _built(fmu_dir, SYSTEM_FILES["osp"])


@pytest.fixture(scope="session", params=["fmi2", "fmi3"])
def fmu_path(request, fmu_dir) -> Path:
    """Each FMU in turn."""
    return fmu_dir / FMU_FILES[request.param]


# --- a thin low-level driver over fmpy's FMU2Slave / FMU3Slave --------------------------------
_EXTRACTED: dict[str, str] = {}
_COUNTER = itertools.count()
# fmpy's native logger proxy (needed for the FMI 2.0 varargs) keeps one Python logger for the
# process, so all FMI 2.0 instances share one callback that dispatches on the instance name.
_FMI2_SINKS: dict[str, list] = {}
_FMI2_CALLBACKS = []


def libcosim_initial_values(ex, idx, variables, values: dict) -> None:
    """Set start values of slave `idx` of a libcosim execution by name, with the setter of each
    value's type (variables: name -> libcosim variable description)."""
    for name, value in values.items():
        ref = variables[name].reference
        if isinstance(value, str):
            ex.string_initial_value(idx, ref, value)
        elif isinstance(value, bool):
            ex.boolean_initial_value(idx, ref, value)
        elif isinstance(value, int):
            ex.integer_initial_value(idx, ref, value)
        else:
            ex.real_initial_value(idx, ref, value)


def _fmi2_callbacks():
    if not _FMI2_CALLBACKS:
        from ctypes import byref

        from fmpy.fmi2 import (calloc, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                               fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, free)
        from fmpy.logging import addLoggerProxy

        def log2(env, instance, status, category, message):
            sink = _FMI2_SINKS.get(instance.decode("utf-8") if instance else "")
            if sink is not None:
                sink.append((int(status), message.decode("utf-8")))

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(log2)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(byref(cb))
        _FMI2_CALLBACKS.append((cb, log2))
    return _FMI2_CALLBACKS[0][0]


class FMUInstance:
    """One FMU instance through fmpy's low-level API, with the log messages collected.

    Same calls for FMI 2.0 and 3.0: initialize(**start values), step(h, **inputs), get(*names),
    outputs(), state()/restore()/serialize()/deserialize(), close(). `messages` holds
    (status, message) tuples received through the logger callback.
    """

    def __init__(self, path: Path, *, logging: bool = True, name: str = "gear"):
        from fmpy import extract, read_model_description

        self.path = Path(path)
        self.md = read_model_description(str(path))
        key = str(self.path)
        if key not in _EXTRACTED:
            _EXTRACTED[key] = extract(str(path))
        unzip = _EXTRACTED[key]
        self.fmi3 = self.md.fmiVersion.startswith("3")
        self.variables = {v.name: v for v in self.md.modelVariables}
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.output_names = [v.name for v in self.md.modelVariables if v.causality == "output"]
        self.output_vrs = [self.vr[n] for n in self.output_names]
        self.messages: list[tuple[int, str]] = []
        self.time = 0.0
        name = f"{name}-{next(_COUNTER)}"
        self.name = name
        args = dict(guid=self.md.guid, unzipDirectory=unzip,
                    modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        if self.fmi3:
            from fmpy.fmi3 import FMU3Slave

            def log3(env, status, category, message):
                self.messages.append((int(status), message.decode("utf-8")))

            self.fmu = FMU3Slave(**args)
            self.fmu.instantiate(loggingOn=logging, logMessage=log3)
        else:
            from fmpy.fmi2 import FMU2Slave

            _FMI2_SINKS[name] = self.messages
            self.fmu = FMU2Slave(**args)
            self.fmu.instantiate(callbacks=_fmi2_callbacks(), loggingOn=logging)
        self._open = True

    # values
    def _typed(self, name):
        v = self.variables[name]
        return v.type, v.valueReference

    def set(self, **values):
        f = self.fmu
        for name, value in values.items():
            t, vr = self._typed(name)
            if t in ("Real", "Float64"):
                (f.setFloat64 if self.fmi3 else f.setReal)([vr], [float(value)])
            elif t in ("Integer", "Int32"):
                (f.setInt32 if self.fmi3 else f.setInteger)([vr], [int(value)])
            elif t == "Boolean":
                f.setBoolean([vr], [bool(value)])
            elif t == "String":
                f.setString([vr], [str(value)])
            else:
                raise TypeError(t)

    def get(self, name):
        f = self.fmu
        t, vr = self._typed(name)
        if t in ("Real", "Float64"):
            return (f.getFloat64 if self.fmi3 else f.getReal)([vr])[0]
        if t in ("Integer", "Int32"):
            return (f.getInt32 if self.fmi3 else f.getInteger)([vr])[0]
        if t == "Boolean":
            return bool(f.getBoolean([vr])[0])
        if t == "String":
            s = f.getString([vr])[0]
            return s.decode() if isinstance(s, bytes) else s
        raise TypeError(t)

    def outputs(self):
        import numpy as np
        f = self.fmu
        return np.array((f.getFloat64 if self.fmi3 else f.getReal)(self.output_vrs))

    # life cycle
    def initialize(self, start_time: float = 0.0, **values):
        f = self.fmu
        if self.fmi3:
            f.enterInitializationMode(startTime=start_time)
        else:
            f.setupExperiment(startTime=start_time)
            f.enterInitializationMode()
        self.set(**values)
        f.exitInitializationMode()
        self.time = start_time
        return self

    def step(self, h: float, **inputs):
        if inputs:
            self.set(**inputs)
        self.fmu.doStep(self.time, h)
        self.time += h
        return self.outputs()

    def run(self, steps, **inputs):
        """Steps of the given sizes; returns the outputs after each step (array (n, 10))."""
        import numpy as np
        if inputs:
            self.set(**inputs)
        return np.array([self.step(h) for h in steps])

    # state
    def state(self):
        return self.fmu.getFMUState()

    def restore(self, state, time=None):
        self.fmu.setFMUState(state)
        if time is not None:
            self.time = time

    def serialize(self, state) -> bytes:
        return self.fmu.serializeFMUState(state)

    def deserialize(self, data: bytes):
        return self.fmu.deserializeFMUState(data) if self.fmi3 else self.fmu.deSerializeFMUstate(data)

    def free_state(self, state):
        self.fmu.freeFMUState(state)

    def close(self):
        if self._open:
            self._open = False
            try:
                self.fmu.terminate()
            finally:
                self.fmu.freeInstance()
                _FMI2_SINKS.pop(self.name, None)


@pytest.fixture
def open_fmu():
    """Factory: open_fmu(path, logging=True, name=...) -> FMUInstance; all closed at teardown."""
    opened: list[FMUInstance] = []

    def factory(path, **kwargs) -> FMUInstance:
        inst = FMUInstance(path, **kwargs)
        opened.append(inst)
        return inst

    yield factory
    for inst in reversed(opened):
        try:
            inst.close()
        except Exception:  # an instance that already failed may refuse terminate
            pass
