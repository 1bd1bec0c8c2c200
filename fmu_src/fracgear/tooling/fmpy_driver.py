"""Drive an FMU through fmpy's low-level API (FMU2Slave / FMU3Slave), the same calls for FMI 2.0 and 3.0.

Used by the tests, the co-simulation example and the FMU benchmark (the one copy of this
plumbing); not bundled into the FMUs. :class:`Instance` opens one FMU instance, sets and gets
values by name with the setter of each variable's type, initialises, steps, saves and restores
FMU states and collects the log messages the FMU sends (``messages``: (status, text) tuples).
fmpy is imported when an instance is opened.
"""
from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np

_EXTRACTED: dict[str, str] = {}
_COUNTER = itertools.count()
# fmpy's native logger proxy (needed for the FMI 2.0 varargs) keeps one Python logger for the
# process, so all FMI 2.0 instances share one callback that dispatches on the instance name.
_FMI2_SINKS: dict[str, list] = {}
_FMI2_CALLBACKS: list = []
_REAL, _INTEGER = ("Real", "Float64"), ("Integer", "Int32")


def _fmi2_callbacks():
    if not _FMI2_CALLBACKS:
        from ctypes import byref

        from fmpy.fmi2 import (
            calloc,
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
            free,
        )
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


class Instance:
    """One FMU instance through fmpy's low-level API.

    initialize(start_time, **start values), step(h, **inputs) -> outputs, run(steps), get(name),
    set(**values), outputs(), state()/restore()/serialize()/deserialize()/free_state(), close().
    ``fmu`` is fmpy's slave object, ``vr`` the value references by name, ``time`` the
    communication point the next step starts from. ``unzip_dir``: the FMU's extracted folder, if
    it is extracted already (otherwise it is extracted once per process).
    """

    def __init__(self, path, *, logging: bool = True, name: str = "fmu", unzip_dir=None):
        from fmpy import extract, read_model_description

        self.path = Path(path)
        self.md = read_model_description(str(path))
        key = str(self.path.resolve())
        if unzip_dir is not None:         # already extracted (e.g. once for many processes)
            _EXTRACTED[key] = str(unzip_dir)
        elif key not in _EXTRACTED:
            _EXTRACTED[key] = extract(str(path))
        self.fmi3 = self.md.fmiVersion.startswith("3")
        self.variables = {v.name: v for v in self.md.modelVariables}
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.output_names = [v.name for v in self.md.modelVariables if v.causality == "output"]
        self.output_vrs = [self.vr[n] for n in self.output_names]
        # outputs read per type (Real/Float64 and Integer/Int32 ones, e.g. the contact states)
        kinds = [self.variables[n].type in _INTEGER for n in self.output_names]
        self._real_out = [k for k, i in enumerate(kinds) if not i]
        self._int_out = [k for k, i in enumerate(kinds) if i]
        self.messages: list[tuple[int, str]] = []
        self.time = 0.0
        self.name = f"{name}-{next(_COUNTER)}"
        args = dict(guid=self.md.guid, unzipDirectory=_EXTRACTED[key],
                    modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=self.name)
        if self.fmi3:
            from fmpy.fmi3 import FMU3Slave

            def log3(env, status, category, message):
                self.messages.append((int(status), message.decode("utf-8")))

            self.fmu = FMU3Slave(**args)
            self.fmu.instantiate(loggingOn=logging, logMessage=log3)
        else:
            from fmpy.fmi2 import FMU2Slave

            _FMI2_SINKS[self.name] = self.messages
            self.fmu = FMU2Slave(**args)
            self.fmu.instantiate(callbacks=_fmi2_callbacks(), loggingOn=logging)
        self._open = True

    # --- values ---------------------------------------------------------------------------------
    def set(self, **values) -> None:
        f = self.fmu
        for name, value in values.items():
            v = self.variables[name]
            if v.type in _REAL:
                (f.setFloat64 if self.fmi3 else f.setReal)([v.valueReference], [float(value)])
            elif v.type in _INTEGER:
                (f.setInt32 if self.fmi3 else f.setInteger)([v.valueReference], [int(value)])
            elif v.type == "Boolean":
                f.setBoolean([v.valueReference], [bool(value)])
            elif v.type == "String":
                f.setString([v.valueReference], [str(value)])
            else:
                raise TypeError(f"{name}: type {v.type} is not supported")

    def get(self, name):
        f, v = self.fmu, self.variables[name]
        if v.type in _REAL:
            return (f.getFloat64 if self.fmi3 else f.getReal)([v.valueReference])[0]
        if v.type in _INTEGER:
            return (f.getInt32 if self.fmi3 else f.getInteger)([v.valueReference])[0]
        if v.type == "Boolean":
            return bool(f.getBoolean([v.valueReference])[0])
        if v.type == "String":
            s = f.getString([v.valueReference])[0]
            return s.decode() if isinstance(s, bytes) else s
        raise TypeError(f"{name}: type {v.type} is not supported")

    def outputs(self) -> np.ndarray:
        """All outputs in the order of ``output_names`` (integers as floats)."""
        f, vrs = self.fmu, self.output_vrs
        out = np.empty(len(vrs))
        out[self._real_out] = (f.getFloat64 if self.fmi3 else f.getReal)([vrs[k] for k in self._real_out])
        if self._int_out:
            out[self._int_out] = (f.getInt32 if self.fmi3 else f.getInteger)([vrs[k] for k in self._int_out])
        return out

    # --- life cycle -------------------------------------------------------------------------------
    def initialize(self, start_time: float = 0.0, **values) -> Instance:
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

    def step(self, h: float, **inputs) -> np.ndarray:
        if inputs:
            self.set(**inputs)
        self.fmu.doStep(self.time, h)
        self.time += h
        return self.outputs()

    def run(self, steps, **inputs) -> np.ndarray:
        """Steps of the given sizes; the outputs after each step (one row per step)."""
        if inputs:
            self.set(**inputs)
        return np.array([self.step(h) for h in steps])

    # --- FMU state ---------------------------------------------------------------------------------
    def state(self):
        return self.fmu.getFMUState()

    def restore(self, state, time=None) -> None:
        self.fmu.setFMUState(state)
        if time is not None:
            self.time = time

    def serialize(self, state) -> bytes:
        return self.fmu.serializeFMUState(state)

    def deserialize(self, data: bytes):
        return self.fmu.deserializeFMUState(data) if self.fmi3 else self.fmu.deSerializeFMUstate(data)

    def free_state(self, state) -> None:
        self.fmu.freeFMUState(state)

    def close(self) -> None:
        if self._open:
            self._open = False
            try:
                self.fmu.terminate()
            finally:
                self.fmu.freeInstance()
                _FMI2_SINKS.pop(self.name, None)
