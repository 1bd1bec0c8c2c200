"""What differs between FMI 2.0 and FMI 3.0, in one small object per version.

A :class:`Binding` says how a model's variable table maps onto one FMI version and onto the
pythonfmu package that exports it: the value-reference offset and the independent variable, the
XML type names and the few modelDescription attributes that differ, the status enum used for
logging, the result doStep returns, and where a failure can be reported (see docs/fmu.md,
"Error contract"). pythonfmu is imported only when a slave runs, so the modelDescription writer
works without it (the native FMU's builder uses it too).
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any

OK, WARNING, DISCARD, ERROR, FATAL = 0, 1, 2, 3, 4


@dataclass(frozen=True)
class Binding:
    """One FMI version.

    vr_offset: value reference of the first variable of the table; time_vr: value reference of the
    independent variable ``time`` (None: FMI 2.0 lists none); types: XML element of each kind;
    token: name of the root attribute holding the GUID; capabilities: the CoSimulation flags in
    the order pythonfmu writes them; printf_logger: the importer's logger formats messages
    printf-style (FMI 2.0: "%" must be escaped); fails_at_initialisation: an invalid parameter set
    makes exitInitializationMode fail (FMI 2.0, see :data:`FMI2`) instead of the first doStep.
    """

    version: str
    vr_offset: int
    time_vr: int | None
    types: dict
    token: str
    capabilities: tuple[str, ...]
    printf_logger: bool
    fails_at_initialisation: bool
    pythonfmu: str                      # the exporting package (status enum, step result, version)

    def status(self, level: int) -> Any:
        """pythonfmu's status enum member for `level` (OK ... FATAL)."""
        enum = "Fmi2Status" if self.version == "2.0" else "Fmi3Status"
        module = "pythonfmu.enums" if self.version == "2.0" else "pythonfmu3"
        return getattr(importlib.import_module(module), enum)(level)

    def step_result(self, level: int) -> Any:
        """The value do_step returns for status `level` (OK, DISCARD or ERROR)."""
        if self.version == "2.0":
            return FMI2_STEP_RESULTS[level]
        from pythonfmu3.fmi3slave import Fmi3StepResult
        return Fmi3StepResult(status=self.status(level))

    def generation_tool(self) -> str:
        """The generationTool pythonfmu itself writes, e.g. "PythonFMU 0.7.0"."""
        version = importlib.import_module(f"{self.pythonfmu}._version").__version__
        return f"{'PythonFMU' if self.version == '2.0' else 'PythonFMU3'} {version}"

    @property
    def failing_call(self) -> str:
        """The call that fails when the parameter set is invalid (for messages)."""
        return "exitInitializationMode" if self.fails_at_initialisation else "the first doStep"


@dataclass(frozen=True)
class StepResult:
    """What an FMI 2.0 do_step returns: the binary build_fmu.py builds (fmu_src/pythonfmu_export)
    reports `status`; pythonfmu 0.7.0's own binary (kept for Windows) takes its truth value, true
    for OK only (False: fmi2Discard, and fmi2Terminated answers true)."""

    status: int

    def __bool__(self) -> bool:
        return self.status == OK


# OK is True: both binaries take it for OK without an attribute lookup (a per-step cost)
FMI2_STEP_RESULTS = (True, *(StepResult(level) for level in (WARNING, DISCARD, ERROR, FATAL)))


# FMI 2.0 through pythonfmu 0.7.0. Its wrapper as build_fmu.py builds it for Linux
# (fmu_src/pythonfmu_export) returns the status a callback gives (a StepResult from doStep, an
# Fmi2Status from exitInitializationMode: an invalid parameter set is Error there) and logs Warning
# and above also with debug logging off; it tells the slave so (Slave.reports_status). pythonfmu's
# own binary (Windows) makes doStep OK or Discard (then fmi2Terminated = true, which fmpy takes for
# the end of the simulation) and reports only an exception in exitInitializationMode (fmi2Fatal;
# the instance stays alive); it passes messages only with debug logging on, so the slave also
# writes Error messages to stderr (see Slave._log).
FMI2 = Binding(
    version="2.0", vr_offset=0, time_vr=None, token="guid", printf_logger=True, fails_at_initialisation=True,
    types={"real": "Real", "integer": "Integer", "boolean": "Boolean", "string": "String"},
    capabilities=("needsExecutionTool", "canHandleVariableCommunicationStepSize", "canInterpolateInputs",
                  "canBeInstantiatedOnlyOncePerProcess", "canGetAndSetFMUstate", "canSerializeFMUstate",
                  "modelIdentifier", "canNotUseMemoryManagementFunctions"),
    pythonfmu="pythonfmu")

# FMI 3.0 through pythonfmu3, which passes doStep's status through (fmi3Error) and forwards Warning
# and Error messages to the importer also with debug logging off. An invalid parameter set is
# reported at exitInitializationMode as under FMI 2.0. Its wrapper as build_fmu.py builds it for Linux
# (fmu_src/pythonfmu3_export) returns the Fmi3Status exit_initialization_mode gives (Error) and tells
# the slave so (Slave.reports_status); pythonfmu3 0.3.4's own binary (Windows) ignores that return
# value and answers every Python exception with fmi3Fatal (never fmi3Error), so under it the slave
# raises there (Fatal; the instance stays alive).
FMI3 = Binding(
    version="3.0", vr_offset=1, time_vr=0, token="instantiationToken", printf_logger=False,
    fails_at_initialisation=True,
    types={"real": "Float64", "integer": "Int32", "boolean": "Boolean", "string": "String"},
    capabilities=("needsExecutionTool", "canBeInstantiatedOnlyOncePerProcess", "canGetAndSetFMUState",
                  "canSerializeFMUState", "modelIdentifier", "canHandleVariableCommunicationStepSize"),
    pythonfmu="pythonfmu3")
