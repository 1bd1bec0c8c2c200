"""FMI plumbing shared by the FMI 2.0 and FMI 3.0 slaves (no physics here).

The slave classes in ``fmu_src/`` (pythonfmu for FMI 2.0, pythonfmu3 for FMI 3.0) are thin: they
combine :class:`GearTransmissionMixin` with the pythonfmu base class and supply the few things
that differ between the two FMI versions (status enum, variable classes, XML dialect). This
module holds

- the variable table (:data:`VARIABLES`): gear parameters taken from ``train.PARAMETERS``, the
  solver settings, initial conditions, the torque inputs and the outputs, with units,
  descriptions, start values and ranges;
- the unit definitions and the XML post-processing that gives the modelDescription its units,
  ranges, ``DefaultExperiment`` and ``ModelStructure`` (pythonfmu 0.7.0 writes none of these);
- the callbacks: parameter checks, initialisation (``GearTrain`` + ``make_stepper``), ``do_step``,
  fast getters/setters, logging with FMI status, FMU state get/set;
- an exact, pickle-free serialisation of FMU states (numpy arrays bit for bit).

No callback lets an exception escape into pythonfmu: there an exception becomes ``Fatal`` and
the Python instance is released. Errors are logged (they reach the importer when logging is on)
and reported through the only status channel pythonfmu offers, ``do_step`` (pythonfmu and
pythonfmu3 ignore the return values of every other callback):

- a rejected step (non-finite or too large torques, a bad step size, a communication point that
  does not continue the FMU's time) leaves the state unchanged and returns Discard;
- an invalid parameter set, and every call the FMI standard would answer with Error (a failed
  setFMUstate, changing a fixed parameter after initialisation, setting an output or an unknown
  value reference) put the instance into an error state: it keeps its last consistent state and
  values, and every ``doStep`` fails (FMI 2.0 ``fmi2Discard``, FMI 3.0 ``fmi3Error``) until a valid
  FMU state is restored or the instance is reset.

See docs/reliability.md.
"""
from __future__ import annotations

import json
import math
import struct
from dataclasses import dataclass
from typing import Any, Optional
from xml.etree.ElementTree import Element, SubElement

import numpy as np

from . import __version__
from .steppers import OUTPUT_NAMES, SOLVERS, make_stepper
from .train import PARAMETERS, GearTrain

MODEL_NAME = "GearTransmission"
MODEL_DESCRIPTION = ("Two-stage spur gear transmission with fractional Kelvin-Voigt tooth coupling "
                     "(Hedrih & Nikolic-Stanojevic 2010, corrected): torque inputs, angle/speed/"
                     "mesh deflection/tooth force outputs")
AUTHOR = "fracgear"
LICENSE = "MIT"

DEFAULT_START_TIME = 0.0
DEFAULT_STOP_TIME = 0.01     # s: a load step at 1 ms has rung out (modes at 5.6 and 10.5 kHz)
DEFAULT_STEP_SIZE = 1e-5     # s: ~10 samples per period of the fastest mode

# Range of the memory solver's `tolerance` as enforced by fracgear.steppers.MemoryStepper.
TOLERANCE_RANGE = (1e-12, 1e-2)

RPM_PER_RAD_S = 60.0 / (2.0 * math.pi)
DEG_PER_RAD = 180.0 / math.pi

# Base-unit exponents (FMI UnitDefinitions). Units not listed get no BaseUnit: the fractional
# coefficients' unit N.s^alpha/m has a non-integer exponent of s that FMI cannot express.
BASE_UNITS: dict[str, dict[str, int]] = {
    "1": {},
    "s": {"s": 1},
    "m": {"m": 1},
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "kg.m2": {"kg": 1, "m": 2},
    "N": {"kg": 1, "m": 1, "s": -2},
    "N/m": {"kg": 1, "s": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
}
DISPLAY_UNITS: dict[str, tuple[tuple[str, float], ...]] = {
    "rad/s": (("rpm", RPM_PER_RAD_S),),
    "rad": (("deg", DEG_PER_RAD),),
}


@dataclass(frozen=True)
class Var:
    """One FMU variable.

    kind: "real" | "integer" | "boolean" | "string"; role: "parameter" (gear parameter of
    GearTrain), "setting" (solver settings, initial conditions), "input" or "output";
    index: position in the torque vector (inputs) or in ``stepper.outputs`` (outputs).
    """

    name: str
    kind: str
    role: str
    description: str
    unit: Optional[str] = None
    start: Any = None
    minimum: Optional[float] = None
    maximum: Optional[float] = None
    display_unit: Optional[str] = None
    index: int = -1

    @property
    def causality(self) -> str:
        return {"parameter": "parameter", "setting": "parameter"}.get(self.role, self.role)

    @property
    def variability(self) -> str:
        return "fixed" if self.causality == "parameter" else "continuous"


def _gear_parameter(p) -> Var:
    description = p.description
    if p.unit.startswith("N.s^"):
        description += (f" (unit {p.unit}: the exponent of s is fractional, so the unit has no FMI "
                        "base-unit definition)")
    return Var(
        name=p.name, kind="integer" if p.integer else "real", role="parameter",
        description=description, unit=p.unit, start=p.default,
        minimum=p.minimum if math.isfinite(p.minimum) else None,
        maximum=p.maximum if math.isfinite(p.maximum) else None,
        display_unit="deg" if p.unit == "rad" else None,
    )


_SHAFTS = (("in", "pinion shaft (gear 1)"), ("mid", "intermediate shaft (gears 2 and 3)"),
           ("out", "output shaft (gear 4)"))


def _build_table() -> tuple[Var, ...]:
    v: list[Var] = [_gear_parameter(p) for p in PARAMETERS]
    v.append(Var("solver", "string", "setting",
                 f"solver: {', '.join(repr(s) for s in SOLVERS)} ('memory': exact stepping of a "
                 "sum-of-exponentials kernel, any step; 'modal': the paper's modal series, needs "
                 "proportional coupling; 'reference': full-history Newmark scheme, constant step)",
                 start="memory"))
    v.append(Var("tolerance", "real", "setting",
                 "target relative accuracy of the memory solver's fractional kernel",
                 unit="1", start=1e-6, minimum=TOLERANCE_RANGE[0], maximum=TOLERANCE_RANGE[1]))
    for key, shaft in _SHAFTS:
        v.append(Var(f"theta_{key}_0", "real", "setting",
                     f"initial angle of the {shaft}, positive in its running direction",
                     unit="rad", start=0.0))
    for key, shaft in _SHAFTS:
        v.append(Var(f"omega_{key}_0", "real", "setting",
                     f"initial angular speed of the {shaft}, positive in its running direction",
                     unit="rad/s", start=0.0, display_unit="rpm"))
    v.append(Var("start_quasi_static", "boolean", "setting",
                 "start in the quasi-static state of the initial torques (mesh deflections balancing "
                 "them, no start-up transient) on top of the initial angles",
                 start=False))
    v.append(Var("tau_in", "real", "input",
                 "driving torque on the pinion shaft, positive in its running direction",
                 unit="N.m", start=0.0, index=0))
    v.append(Var("tau_mid", "real", "input",
                 "external torque on the intermediate shaft (normally 0), positive in its running direction",
                 unit="N.m", start=0.0, index=1))
    v.append(Var("tau_out", "real", "input",
                 "external torque on the output shaft, positive in its running direction "
                 "(a resisting load is negative)",
                 unit="N.m", start=0.0, index=2))
    descriptions = {
        "theta_in": ("angle of the pinion shaft, positive in its running direction", "rad", None),
        "theta_mid": ("angle of the intermediate shaft, positive in its running direction", "rad", None),
        "theta_out": ("angle of the output shaft, positive in its running direction", "rad", None),
        "omega_in": ("angular speed of the pinion shaft", "rad/s", "rpm"),
        "omega_mid": ("angular speed of the intermediate shaft", "rad/s", "rpm"),
        "omega_out": ("angular speed of the output shaft", "rad/s", "rpm"),
        "delta_1": ("stage 1 mesh deflection along the line of action, r_1*theta_in - r_2*theta_mid "
                    "(positive when the pinion leads)", "m", None),
        "delta_2": ("stage 2 mesh deflection along the line of action, r_3*theta_mid - r_4*theta_out "
                    "(positive when the intermediate shaft leads)", "m", None),
        "F_mesh_1": ("stage 1 tooth force c_1*delta_1 + c_alpha_1*D^alpha_1 delta_1 "
                     "(positive when it resists the pinion and drives the intermediate shaft)", "N", None),
        "F_mesh_2": ("stage 2 tooth force c_2*delta_2 + c_alpha_2*D^alpha_2 delta_2 "
                     "(positive when it resists the intermediate shaft and drives the output shaft)", "N", None),
    }
    for i, name in enumerate(OUTPUT_NAMES):
        d, unit, du = descriptions[name]
        v.append(Var(name, "real", "output", d, unit=unit, display_unit=du, index=i))
    names = [x.name for x in v]
    assert len(set(names)) == len(names), "duplicate variable names"
    return tuple(v)


VARIABLES: tuple[Var, ...] = _build_table()
VARIABLE_BY_NAME = {v.name: v for v in VARIABLES}
GEAR_PARAMETER_NAMES = tuple(p.name for p in PARAMETERS)
_PARAMETER_BY_NAME = {p.name: p for p in PARAMETERS}
INPUT_NAMES = tuple(v.name for v in VARIABLES if v.role == "input")
_N_OUT = len(OUTPUT_NAMES)

STATE_FORMAT = "fracgear-fmu-state"
STATE_VERSION = 2    # 2: records the model and FMI version and the error state ("fault")

# Step checks: a sum of |torques| or |outputs| above this marks a step as "large": the FMU then
# keeps a rollback copy of the solver state before stepping, so that a step that would overflow is
# rejected with the state unchanged. Far above anything physical, far below overflow (1.8e308).
_LARGE = 1e100
_isfinite = math.isfinite


# =================================================================================================
# modelDescription
# =================================================================================================
def _fmt(x) -> str:
    """Exact text for a start/min/max value (repr round-trips doubles; 16 digits do not always)."""
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, int):
        return str(x)
    if isinstance(x, float):
        return repr(x)
    return str(x)


def units_used() -> list[str]:
    seen: list[str] = []
    for v in VARIABLES:
        if v.unit and v.unit not in seen:
            seen.append(v.unit)
    if "s" not in seen:
        seen.append("s")
    return seen


def unit_definitions(units: Optional[list[str]] = None,
                     base_units: dict[str, dict[str, int]] = BASE_UNITS) -> Element:
    """UnitDefinitions of `units` (default: the gear's :func:`units_used`) with base units from
    `base_units` and the display units of :data:`DISPLAY_UNITS`."""
    root = Element("UnitDefinitions")
    for name in (units_used() if units is None else units):
        u = SubElement(root, "Unit", name=name)
        if name in base_units:
            SubElement(u, "BaseUnit", {k: str(e) for k, e in base_units[name].items()})
        for dname, factor in DISPLAY_UNITS.get(name, ()):
            SubElement(u, "DisplayUnit", name=dname, factor=repr(factor))
    return root


def default_experiment(start_time: float = DEFAULT_START_TIME, stop_time: float = DEFAULT_STOP_TIME,
                       step_size: float = DEFAULT_STEP_SIZE) -> Element:
    return Element("DefaultExperiment", startTime=_fmt(start_time),
                   stopTime=_fmt(stop_time), stepSize=_fmt(step_size))


def _common_attributes(v: Var, vr: int) -> dict:
    a = {"name": v.name, "valueReference": str(vr), "description": v.description,
         "causality": v.causality, "variability": v.variability}
    if v.causality == "parameter":
        a["initial"] = "exact"
    elif v.causality == "output":
        a["initial"] = "calculated"
    return a


def _number_attributes(v: Var) -> dict:
    a = {}
    if v.kind == "real":
        if v.unit:
            a["unit"] = v.unit
        if v.display_unit:
            a["displayUnit"] = v.display_unit
    if v.minimum is not None:
        a["min"] = _fmt(int(v.minimum) if v.kind == "integer" else float(v.minimum))
    if v.maximum is not None:
        a["max"] = _fmt(int(v.maximum) if v.kind == "integer" else float(v.maximum))
    if v.start is not None and v.kind != "string":
        a["start"] = _fmt(v.start)
    return a


_FMI2_TYPES = {"real": "Real", "integer": "Integer", "boolean": "Boolean", "string": "String"}
_FMI3_TYPES = {"real": "Float64", "integer": "Int32", "boolean": "Boolean", "string": "String"}


def model_variables_fmi2() -> Element:
    root = Element("ModelVariables")
    for vr, v in enumerate(VARIABLES):
        sv = SubElement(root, "ScalarVariable", _common_attributes(v, vr))
        a = _number_attributes(v)
        if v.kind == "string":
            a["start"] = str(v.start)
        SubElement(sv, _FMI2_TYPES[v.kind], a)
    return root


def model_structure_fmi2() -> Element:
    root = Element("ModelStructure")
    outputs = SubElement(root, "Outputs")
    initial = SubElement(root, "InitialUnknowns")
    for i, v in enumerate(VARIABLES):
        if v.causality == "output":
            # outputs are states of the train: no direct feed-through from the torque inputs
            SubElement(outputs, "Unknown", index=str(i + 1), dependencies="")
            # in initialisation they depend on the parameters and (quasi-static start) the inputs
            SubElement(initial, "Unknown", index=str(i + 1))
    return root


FMI3_TIME_VR = 0
FMI3_VR_OFFSET = 1   # value reference of VARIABLES[k] in the FMI 3.0 FMU is k + 1 (0 is time)


def model_variables_fmi3() -> Element:
    root = Element("ModelVariables")
    SubElement(root, "Float64", name="time", valueReference=str(FMI3_TIME_VR),
               description="simulation time", causality="independent", variability="continuous",
               unit="s")
    for k, v in enumerate(VARIABLES):
        a = _common_attributes(v, k + FMI3_VR_OFFSET)
        a.update(_number_attributes(v))
        el = SubElement(root, _FMI3_TYPES[v.kind], a)
        if v.kind == "string":
            SubElement(el, "Start", value=str(v.start))
    return root


def model_structure_fmi3() -> Element:
    root = Element("ModelStructure")
    outs = [k + FMI3_VR_OFFSET for k, v in enumerate(VARIABLES) if v.causality == "output"]
    for vr in outs:
        SubElement(root, "Output", valueReference=str(vr), dependencies="")
    for vr in outs:
        SubElement(root, "InitialUnknown", valueReference=str(vr))
    return root


def _replace_or_insert(root: Element, new: Element, after: tuple[str, ...]) -> None:
    """Put `new` in root, replacing an element of the same tag, else after the last of `after`."""
    for i, child in enumerate(list(root)):
        if child.tag == new.tag:
            root.remove(child)
            root.insert(i, new)
            return
    pos = 0
    for i, child in enumerate(list(root)):
        if child.tag in after:
            pos = i + 1
    root.insert(pos, new)


def set_model_metadata(root: Element, description: str) -> Element:
    """Model metadata of a fracgear FMU and the common capability flag; returns CoSimulation."""
    root.set("description", description)
    root.set("author", AUTHOR)
    root.set("license", LICENSE)
    root.set("version", __version__)
    root.set("variableNamingConvention", "structured")
    cs = root.find("CoSimulation")
    if cs is None:
        raise RuntimeError("modelDescription has no CoSimulation element")
    cs.set("canHandleVariableCommunicationStepSize", "true")
    return cs


def put_fmi2_sections(root: Element, cs: Element, units: Element, experiment: Element,
                      variables: Element, structure: Element) -> None:
    """FMI 2.0 capability flags and the generated sections, each in its place."""
    cs.set("canGetAndSetFMUstate", "true")
    cs.set("canSerializeFMUstate", "true")
    cs.set("canInterpolateInputs", "false")
    cs.set("canNotUseMemoryManagementFunctions", "true")
    head = ("CoSimulation", "ModelExchange")
    _replace_or_insert(root, units, head)
    _replace_or_insert(root, experiment, head + ("UnitDefinitions", "TypeDefinitions", "LogCategories"))
    _replace_or_insert(root, variables, head + ("UnitDefinitions", "TypeDefinitions",
                                                "LogCategories", "DefaultExperiment",
                                                "VendorAnnotations"))
    _replace_or_insert(root, structure, ("ModelVariables",))


def finish_model_description(root: Element, fmi_version: str) -> Element:
    """Complete the modelDescription written by pythonfmu/pythonfmu3 (in place; returns root).

    Sets model metadata and capability flags, and replaces UnitDefinitions, DefaultExperiment,
    ModelVariables and ModelStructure by the ones generated from the variable table.
    """
    cs = set_model_metadata(root, MODEL_DESCRIPTION)
    if fmi_version == "2.0":
        put_fmi2_sections(root, cs, unit_definitions(), default_experiment(), model_variables_fmi2(),
                          model_structure_fmi2())
    elif fmi_version == "3.0":
        cs.set("canGetAndSetFMUState", "true")
        cs.set("canSerializeFMUState", "true")
        head = ("ModelExchange", "CoSimulation", "ScheduledExecution")
        _replace_or_insert(root, unit_definitions(), head)
        _replace_or_insert(root, default_experiment(), head + ("UnitDefinitions", "TypeDefinitions", "LogCategories"))
        _replace_or_insert(root, model_variables_fmi3(), head + ("UnitDefinitions", "TypeDefinitions",
                                                                 "LogCategories", "DefaultExperiment"))
        _replace_or_insert(root, model_structure_fmi3(), ("ModelVariables",))
    else:
        raise ValueError(f"unsupported FMI version {fmi_version!r}")
    return root


# =================================================================================================
# FMU state serialisation: JSON structure + raw array bytes, exact and without pickle
# =================================================================================================
_MAGIC = b"FRACGEAR-FMU-STATE\x00"


def state_to_bytes(state: Any) -> bytes:
    """Serialise a state made of dict/list/tuple/str/bool/int/float/None/complex/numpy arrays."""
    blobs: list[bytes] = []
    offset = [0]

    def enc(x):
        if x is None or isinstance(x, (bool, str)):
            return x
        if isinstance(x, float):        # includes np.float64; repr round-trips, NaN/inf allowed
            return float(x)
        if isinstance(x, int):
            return int(x)
        if isinstance(x, np.ndarray) or isinstance(x, np.generic):
            a = np.asarray(x)
            if a.dtype.hasobject:
                raise TypeError("object arrays cannot be serialised")
            raw = np.ascontiguousarray(a).tobytes()
            blobs.append(raw)
            d = {"__ndarray__": [offset[0], len(raw)], "dtype": a.dtype.str, "shape": list(a.shape),
                 "scalar": isinstance(x, np.generic)}
            offset[0] += len(raw)
            return d
        if isinstance(x, complex):
            return {"__complex__": [x.real, x.imag]}
        if isinstance(x, tuple):
            return {"__tuple__": [enc(i) for i in x]}
        if isinstance(x, list):
            return [enc(i) for i in x]
        if isinstance(x, dict):
            if not all(isinstance(k, str) for k in x):
                raise TypeError("state dict keys must be strings")
            if any(k.startswith("__") and k.endswith("__") for k in x):
                return {"__dict__": {k: enc(i) for k, i in x.items()}}
            return {k: enc(i) for k, i in x.items()}
        raise TypeError(f"cannot serialise a {type(x).__name__} in an FMU state")

    header = json.dumps(enc(state), allow_nan=True, separators=(",", ":")).encode("utf-8")
    return _MAGIC + struct.pack("<Q", len(header)) + header + b"".join(blobs)


def state_from_bytes(data: bytes) -> Any:
    """Inverse of state_to_bytes; raises ValueError on malformed input."""
    data = bytes(data)
    if not data.startswith(_MAGIC):
        raise ValueError("not a serialised GearTransmission FMU state (bad magic)")
    pos = len(_MAGIC)
    if len(data) < pos + 8:
        raise ValueError("truncated FMU state")
    (n,) = struct.unpack_from("<Q", data, pos)
    pos += 8
    if len(data) < pos + n:
        raise ValueError("truncated FMU state")
    try:
        tree = json.loads(data[pos:pos + n].decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"corrupt FMU state header: {e}") from None
    blob = memoryview(data)[pos + n:]

    def dec(x):
        if isinstance(x, list):
            return [dec(i) for i in x]
        if isinstance(x, dict):
            if "__ndarray__" in x:
                off, size = x["__ndarray__"]
                if off < 0 or size < 0 or off + size > len(blob):
                    raise ValueError("corrupt FMU state: array outside the data")
                dt = np.dtype(x["dtype"])
                if dt.hasobject:
                    raise ValueError("corrupt FMU state: object array")
                a = np.frombuffer(blob[off:off + size], dtype=dt).reshape(x["shape"]).copy()
                return a[()] if x.get("scalar") else a
            if "__complex__" in x:
                return complex(*x["__complex__"])
            if "__tuple__" in x:
                return tuple(dec(i) for i in x["__tuple__"])
            if "__dict__" in x:
                return {k: dec(i) for k, i in x["__dict__"].items()}
            return {k: dec(i) for k, i in x.items()}
        return x

    try:
        return dec(tree)
    except (TypeError, KeyError) as e:
        raise ValueError(f"corrupt FMU state: {e}") from None


def fmu_state_to_bytes(state: Any, state_format: str) -> bytes:
    """state_to_bytes that never raises: a failure gives a serialised "invalid" state of `state_format`."""
    try:
        return state_to_bytes(state)
    except Exception as e:  # noqa: BLE001
        return state_to_bytes({"format": state_format, "invalid": f"serialisation failed: {e}"})


def fmu_state_from_bytes(data: bytes, state_format: str) -> Any:
    """state_from_bytes that never raises: a failure gives an "invalid" state of `state_format`."""
    try:
        return state_from_bytes(data)
    except Exception as e:  # noqa: BLE001
        return {"format": state_format, "invalid": f"deserialisation failed: {e}"}


# =================================================================================================
# the slave behaviour
# =================================================================================================
_STATUS_OK, _STATUS_WARNING, _STATUS_DISCARD, _STATUS_ERROR = 0, 1, 2, 3


class SlaveLoggingMixin:
    """``_log(msg, level)`` for pythonfmu/pythonfmu3 slaves; the concrete class sets ``_status``
    (the FMI status enum) and ``_printf_logger`` (True when the importer's logger formats the
    message printf-style, as in FMI 2.0)."""

    _status = None
    _printf_logger = False

    def _log(self, msg: str, level: int):
        try:
            if self._printf_logger:
                msg = msg.replace("%", "%%")   # the FMI 2.0 logger treats the message as a format string
            self.log(msg, self._status(level))
        except Exception:   # never let logging raise into pythonfmu
            pass


class Fmi2Registration:
    """``_register(v, vr, getter, setter)`` creating the pythonfmu (FMI 2.0) variable of a :class:`Var`."""

    def _register(self, v, vr, getter, setter):
        from pythonfmu import Boolean, Fmi2Causality, Fmi2Initial, Fmi2Variability, Integer, Real, String

        causality = {"parameter": Fmi2Causality.parameter, "input": Fmi2Causality.input,
                     "output": Fmi2Causality.output}
        variability = {"fixed": Fmi2Variability.fixed, "continuous": Fmi2Variability.continuous}
        types = {"real": Real, "integer": Integer, "boolean": Boolean, "string": String}
        initial = {"parameter": Fmi2Initial.exact, "output": Fmi2Initial.calculated}.get(v.causality)
        var = types[v.kind](v.name, causality=causality[v.causality], variability=variability[v.variability],
                            initial=initial, description=v.description, getter=getter, setter=setter)
        self.register_variable(var, nested=False)
        assert var.value_reference == vr, (v.name, var.value_reference, vr)


class _TypedAccessCommon:
    """Fast typed getters/setters (no per-variable Python callbacks) over ``_get_values`` /
    ``_set_values`` and the value-reference sets ``_real_vrs``, ``_int_vrs``, ``_bool_vrs``,
    ``_str_vrs``; the types whose names FMI 2.0 and 3.0 share."""

    def get_boolean(self, vrs):
        return self._get_values(vrs, self._bool_vrs, "boolean", False)

    def get_string(self, vrs):
        return self._get_values(vrs, self._str_vrs, "string", "")

    def set_boolean(self, vrs, values):
        self._set_values(vrs, values, "boolean")

    def set_string(self, vrs, values):
        self._set_values(vrs, values, "string")


class Fmi2TypedAccess(_TypedAccessCommon):
    """FMI 2.0 names of the fast typed getters/setters."""

    def get_real(self, vrs):
        return self._get_values(vrs, self._real_vrs, "real", math.nan)

    def get_integer(self, vrs):
        return self._get_values(vrs, self._int_vrs, "integer", 0)

    def set_real(self, vrs, values):
        self._set_values(vrs, values, "real")

    def set_integer(self, vrs, values):
        self._set_values(vrs, values, "integer")


class Fmi3TypedAccess(_TypedAccessCommon):
    """FMI 3.0 names of the fast typed getters/setters."""

    def get_float64(self, vrs):
        return self._get_values(vrs, self._real_vrs, "real", math.nan)

    def get_int32(self, vrs):
        return self._get_values(vrs, self._int_vrs, "integer", 0)

    def set_float64(self, vrs, values):
        self._set_values(vrs, values, "real")

    def set_int32(self, vrs, values):
        self._set_values(vrs, values, "integer")


class GearTransmissionMixin(SlaveLoggingMixin):
    """Behaviour shared by both slaves; combine as ``class X(GearTransmissionMixin, FmiNSlave)``.

    The concrete class sets:
      ``_status``   the FMI status enum (Fmi2Status / Fmi3Status), used for logging;
      ``_vr_offset`` value reference of VARIABLES[0] (0 in FMI 2.0, 1 in FMI 3.0 after `time`);
      ``_time_vr``  value reference of the independent variable or None;
      ``_fmi_version`` "2.0" or "3.0";
      ``_printf_logger`` True when the importer's logger formats the message printf-style (FMI 2.0);
    and implements ``_register(var, vr, getter, setter)`` (create the pythonfmu variable),
    ``_register_time(vr, getter)`` (FMI 3.0 only),
    ``_step_ok()``, ``_step_failed(status)`` (the do_step return values).
    """

    _status = None
    _printf_logger = False
    _vr_offset = 0
    _time_vr: Optional[int] = None
    _fmi_version = "2.0"

    # --- construction ----------------------------------------------------------------------------
    def _setup_gear(self):
        """Call from __init__ after the pythonfmu base __init__."""
        self.modelName = type(self).__name__
        self.description = MODEL_DESCRIPTION
        self.author = AUTHOR
        self.license = LICENSE
        self.version = __version__
        n = self._vr_offset + len(VARIABLES)
        # All values by value reference (Python objects), outputs refreshed lazily after a step.
        self._vals: list = [None] * n
        self._kind: list = [None] * n
        self._tau = np.zeros(3)
        self._start_time = DEFAULT_START_TIME   # from setupExperiment (FMI 2.0; pythonfmu3 does not pass it)
        self._t_comm = DEFAULT_START_TIME       # current communication point (end of the last step)
        self._stepper = None
        self._stepper_key = None
        self._error: Optional[str] = None     # invalid parameter set: reason why the instance cannot step
        self._fault: Optional[str] = None     # error state from a rejected call (sticky until restore/reset)
        self._t_free = True                   # the next doStep may start at any communication point
        self._large = False                   # the last outputs were huge: keep a rollback copy
        self._good_outputs = [0.0] * _N_OUT   # outputs at the last good communication point
        self._init_mode = False
        self._initialized = False
        self._stale = False
        self._dirty = True
        self._input_slot: dict[int, int] = {}
        self._out_slice = slice(0, 0)
        out_vrs = []
        if self._time_vr is not None:
            self._kind[self._time_vr] = "real"
            self._vals[self._time_vr] = self._start_time
            self._register_time(self._time_vr, self._make_getter(self._time_vr))
        for k, v in enumerate(VARIABLES):
            vr = k + self._vr_offset
            self._kind[vr] = v.kind
            self._vals[vr] = v.start if v.role != "output" else 0.0
            if v.role == "input":
                self._input_slot[vr] = v.index
                self._tau[v.index] = float(v.start)
            elif v.role == "output":
                out_vrs.append(vr)
            self._register(v, vr, self._make_getter(vr), self._make_setter(vr))
        assert out_vrs == list(range(out_vrs[0], out_vrs[0] + _N_OUT)), "outputs must be contiguous"
        self._out_slice = slice(out_vrs[0], out_vrs[0] + _N_OUT)
        self._out_vrs = frozenset(out_vrs)
        self._logged = False
        self._real_vrs = frozenset(i for i, k in enumerate(self._kind) if k == "real")
        self._int_vrs = frozenset(i for i, k in enumerate(self._kind) if k == "integer")
        self._bool_vrs = frozenset(i for i, k in enumerate(self._kind) if k == "boolean")
        self._str_vrs = frozenset(i for i, k in enumerate(self._kind) if k == "string")
        self._index_of = {v.name: k + self._vr_offset for k, v in enumerate(VARIABLES)}

    def _make_getter(self, vr):
        def getter():
            if self._stale:
                self._refresh()
            return self._vals[vr]
        return getter

    def _make_setter(self, vr):
        if VARIABLES[vr - self._vr_offset].role == "output":
            return None
        return lambda value: self._set_values((vr,), (value,), self._kind[vr])

    # --- logging, error state ----------------------------------------------------------------------
    def _set_fault(self, reason: str):
        """Enter the error state: doStep fails until a valid FMU state is restored or a reset."""
        if self._fault is None:
            self._fault = reason
        self._log(f"{reason}; the instance is in the error state and will not step until a valid "
                  "FMU state is restored (setFMUstate) or it is reset", _STATUS_ERROR)

    # --- values ----------------------------------------------------------------------------------
    def _refresh(self):
        """Copy the stepper outputs (and time) into the value list after a step."""
        st = self._stepper
        if st is not None:
            self._vals[self._out_slice] = self._good_outputs = st.outputs.tolist()
            if self._time_vr is not None:
                self._vals[self._time_vr] = self._t_comm
        self._stale = False

    def _get_values(self, vrs, allowed, kind, default):
        if self._stale:
            self._refresh()
        if self._dirty and self._init_mode and not self._out_vrs.isdisjoint(vrs):
            self._prepare()   # outputs read in initialisation mode
        vals = self._vals
        try:
            if allowed.issuperset(vrs):
                return [vals[vr] for vr in vrs]
        except TypeError:
            pass
        bad = [vr for vr in vrs if vr not in allowed]
        self._log(f"get {kind}: value reference(s) {bad} are not {kind} variables", _STATUS_ERROR)
        return [vals[vr] if vr in allowed else default for vr in vrs]

    def _set_values(self, vrs, values, kind):
        slots = self._input_slot
        for vr, x in zip(vrs, values):
            slot = slots.get(vr)
            if slot is not None:
                # inputs: stored as is; non-finite values are rejected by do_step
                try:
                    x = float(x)
                except (TypeError, ValueError):
                    self._log(f"{VARIABLES[vr - self._vr_offset].name} = {x!r} is not a number; ignored", _STATUS_ERROR)
                    continue
                self._tau[slot] = x
                self._vals[vr] = x
                if not self._initialized:
                    self._dirty = True    # a quasi-static start depends on the initial torques
                continue
            self._set_parameter(vr, x, kind)

    def _set_parameter(self, vr, x, kind):
        k = vr - self._vr_offset
        if not (0 <= k < len(VARIABLES)) or self._kind[vr] != kind:
            self._set_fault(f"set {kind}: value reference {vr} is not a settable {kind} variable (value {x!r} not set)")
            return
        v = VARIABLES[k]
        if v.role == "output":
            self._set_fault(f"{v.name} is an output and cannot be set (value {x!r} not set)")
            return
        try:
            x = {"real": float, "integer": int, "boolean": bool, "string": str}[kind](x)
        except (TypeError, ValueError):
            self._set_fault(f"{v.name} = {x!r} is not a {kind} (value not set)")
            return
        if self._initialized:
            old = self._vals[vr]
            if x == old and type(x) is type(old):
                return     # re-applying the same value (some importers do) changes nothing
            self._set_fault(f"{v.name} is a fixed parameter and cannot be changed after initialisation "
                            f"(value {x!r} rejected, {old!r} kept)")
            return
        problem = self._check_value(v, x)
        if problem:
            self._log(problem + " (initialisation will fail unless it is corrected)", _STATUS_WARNING)
        self._vals[vr] = x
        self._dirty = True

    @staticmethod
    def _check_value(v: Var, x) -> Optional[str]:
        """Range check of a single value; None when valid (cross-checks happen at initialisation)."""
        if v.role == "parameter":
            try:
                _PARAMETER_BY_NAME[v.name].check(x)
            except ValueError as e:
                return str(e)
            return None
        if v.name == "solver":
            if x not in SOLVERS:
                return f"solver = {x!r} is unknown; valid values: {', '.join(SOLVERS)}"
            return None
        if v.name == "tolerance":
            lo, hi = TOLERANCE_RANGE
            if not (math.isfinite(x) and lo <= x <= hi):
                return f"tolerance = {x!r} is out of range; valid range [{lo:g}, {hi:g}]"
            return None
        if v.kind == "real" and not math.isfinite(x):
            return f"{v.name} = {x!r} is out of range; valid range: finite numbers ({v.unit})"
        return None

    def _value(self, name):
        return self._vals[self._index_of[name]]

    # --- initialisation ------------------------------------------------------------------------
    def _settings(self):
        gear = {n: self._value(n) for n in GEAR_PARAMETER_NAMES}
        solver = self._value("solver")
        tol = self._value("tolerance")
        theta0 = tuple(self._value(f"theta_{k}_0") for k, _ in _SHAFTS)
        omega0 = tuple(self._value(f"omega_{k}_0") for k, _ in _SHAFTS)
        qs = bool(self._value("start_quasi_static"))
        return gear, solver, tol, theta0, omega0, qs

    def _prepare(self):
        """Build GearTrain and stepper from the current values (errors are logged, not raised)."""
        gear, solver, tol, theta0, omega0, qs = self._settings()
        key = (tuple(gear.values()), solver, tol, theta0, omega0, qs, tuple(self._tau) if qs else None)
        self._logged = False
        if key == self._stepper_key:
            self._dirty = False
            return self._stepper is not None
        self._stepper = None
        self._stepper_key = key
        self._dirty = False
        problems = [p for p in (self._check_value(VARIABLE_BY_NAME[n], self._value(n))
                                for n in VARIABLE_BY_NAME if VARIABLE_BY_NAME[n].role in ("parameter", "setting"))
                    if p]
        if problems:
            return self._reject("; ".join(problems))
        if qs and not np.all(np.isfinite(self._tau)):
            return self._reject("start_quasi_static = true needs finite initial torques; got "
                                + ", ".join(f"{n} = {float(t)!r}" for n, t in zip(INPUT_NAMES, self._tau)))
        try:
            try:   # every value is in range (checked above): a failure here is numerical
                train = GearTrain(**gear)
            except ValueError as e:
                return self._reject(f"the parameter set is numerically unusable ({e}); check the magnitudes "
                                    "of J_*, m_*, c_* and c_alpha_*")
            if not (np.all(np.isfinite(train.modal_omega2)) and np.all(np.isfinite(train.mode_shapes))):
                return self._reject("the parameter set is numerically unusable (natural frequencies "
                                    f"{train.natural_frequencies().tolist()!r} Hz)")
            if solver == "modal" and not train.is_proportional:
                k = train.c_alphas / train.stiffnesses
                return self._reject(
                    "solver = 'modal' needs proportional coupling (alpha_1 == alpha_2 and "
                    f"c_alpha_1/c_1 == c_alpha_2/c_2), got alpha_1 = {train.alpha_1!r}, alpha_2 = "
                    f"{train.alpha_2!r}, c_alpha_1/c_1 = {k[0]:.6g}, c_alpha_2/c_2 = {k[1]:.6g}; "
                    "use solver = 'memory' for this parameter set")
            stepper = make_stepper(train, solver, tolerance=tol, theta0=theta0, omega0=omega0,
                                   quasi_static_tau=self._tau.copy() if qs else None)
            if not np.all(np.isfinite(stepper.outputs)):
                return self._reject("the initial state is not finite (initial conditions too large "
                                    "for this parameter set)")
        except ValueError as e:
            return self._reject(str(e))
        except Exception as e:  # noqa: BLE001 - nothing may escape into pythonfmu
            return self._reject(f"{type(e).__name__}: {e}")
        self._stepper = stepper
        self._error = None
        self._refresh()
        return True

    def _reject(self, reason):
        self._error = f"invalid parameters: {reason}"
        self._log(self._error, _STATUS_ERROR)
        self._logged = True
        return False

    # --- FMI callbacks -------------------------------------------------------------------------
    def setup_experiment(self, start_time=0.0, *args, **kwargs):
        try:
            t = float(start_time)
            if math.isfinite(t):
                self._start_time = t
        except (TypeError, ValueError):
            pass

    def enter_initialization_mode(self, *args, **kwargs):
        self._init_mode = True

    def exit_initialization_mode(self):
        self._init_mode = False
        if not self._prepare() and not self._logged:
            self._log(self._error, _STATUS_ERROR)
        self._initialized = True
        self._t_free = True      # pythonfmu3 does not pass the start time: the first doStep sets it
        self._t_comm = self._start_time
        if self._time_vr is not None:
            self._vals[self._time_vr] = self._t_comm

    def terminate(self):
        pass

    def do_step(self, current_time, step_size):
        try:
            return self._do_step(current_time, step_size)
        except Exception as e:  # noqa: BLE001 - last line of defence: nothing may escape into pythonfmu
            try:
                self._step_fault(f"doStep(t = {current_time!r}, h = {step_size!r}) failed: {type(e).__name__}: {e}")
            except Exception:  # noqa: BLE001
                pass
            return self._step_failed(_STATUS_ERROR)

    def _step_fault(self, reason):
        """A step that broke the solver state: error state, the outputs stay the last good ones."""
        self._vals[self._out_slice] = self._good_outputs
        self._stale = False
        self._set_fault(reason)

    def _do_step(self, current_time, step_size):
        st = self._stepper
        if st is None or self._fault is not None:
            if self._fault is not None:
                self._log(f"cannot step: {self._fault} (error state; restore a valid FMU state or reset)",
                          _STATUS_ERROR)
            elif not self._initialized:
                self._log("doStep called before initialisation", _STATUS_ERROR)
            else:
                self._log(f"cannot step: {self._error}", _STATUS_ERROR)
            return self._step_failed(_STATUS_ERROR)
        if not self._t_free and 0.0 < step_size < math.inf:     # a bad step size is rejected below
            if not abs(current_time - self._t_comm) <= 1e-6 * step_size + 16.0 * math.ulp(self._t_comm):
                self._log(f"doStep(t = {current_time!r}, h = {step_size!r}) rejected, state unchanged: "
                          f"the FMU is at t = {self._t_comm!r} (a step must start where the previous one "
                          "ended, or at the time of a restored FMU state)", _STATUS_DISCARD)
                return self._step_failed(_STATUS_DISCARD)
        tau = self._tau
        backup = None
        try:
            t0, t1, t2 = tau.tolist()
            if self._large or not abs(t0) + abs(t1) + abs(t2) < _LARGE:     # (NaN compares False)
                if not (_isfinite(t0) and _isfinite(t1) and _isfinite(t2)):
                    raise ValueError(f"torques (tau_in, tau_mid, tau_out) = {tau.tolist()!r} must be 3 "
                                     "finite numbers (N.m)")
                backup = st.get_state()
            st.step(step_size, tau)
        except ValueError as e:
            self._log(f"doStep(t = {current_time!r}, h = {step_size!r}) rejected, "
                      f"state unchanged: {e}", _STATUS_DISCARD)
            return self._step_failed(_STATUS_DISCARD)
        except Exception as e:  # noqa: BLE001
            if backup is not None:
                st.set_state(backup)
                self._set_fault(f"doStep(t = {current_time!r}, h = {step_size!r}) failed: {type(e).__name__}: {e}")
            else:
                self._step_fault(f"doStep(t = {current_time!r}, h = {step_size!r}) failed: {type(e).__name__}: {e}")
            return self._step_failed(_STATUS_ERROR)
        out = st.outputs
        values = out.tolist()
        if not sum(map(abs, values)) < _LARGE:
            if not np.all(np.isfinite(out)):
                if backup is not None:
                    st.set_state(backup)
                    self._log(f"doStep(t = {current_time!r}, h = {step_size!r}) rejected, state unchanged: "
                              f"the outputs would not be finite (torques {tau.tolist()!r} N.m, step size "
                              "or state too large for this parameter set)", _STATUS_DISCARD)
                    return self._step_failed(_STATUS_DISCARD)
                self._step_fault(f"doStep(t = {current_time!r}, h = {step_size!r}) produced non-finite "
                                 "outputs (torques, step size or parameter magnitudes beyond the numerically "
                                 "usable range); the outputs keep the values of the last good communication point")
                return self._step_failed(_STATUS_ERROR)
            self._large = True
        else:
            self._large = False
        self._good_outputs = values
        self._t_comm = current_time + step_size
        self._t_free = False
        self._stale = True
        return self._step_ok()

    # --- FMU state -----------------------------------------------------------------------------
    def _get_fmu_state(self):
        try:
            if self._stale:
                self._refresh()
            st = self._stepper
            return {
                "format": STATE_FORMAT, "version": STATE_VERSION,
                "model": MODEL_NAME, "fmi": self._fmi_version,
                "values": {v.name: self._vals[k + self._vr_offset]
                           for k, v in enumerate(VARIABLES) if v.role != "output"},
                "start_time": self._start_time,
                "time": self._t_comm,
                "initialized": self._initialized,
                "error": self._error,
                "fault": self._fault,
                "t_free": self._t_free,
                "stepper": None if st is None else st.get_state(),
            }
        except Exception as e:  # noqa: BLE001
            self._log(f"getFMUstate failed: {type(e).__name__}: {e}", _STATUS_ERROR)
            return {"format": STATE_FORMAT, "invalid": f"getFMUstate failed: {e}"}

    def _set_fmu_state(self, state):
        try:
            self._restore(state)
        except Exception as e:  # noqa: BLE001
            # pythonfmu cannot return fmi2Error/fmi3Error here: the instance keeps its previous state
            # but refuses to step, so an importer that goes on after a failed rollback cannot get
            # results that silently continue from the wrong state.
            self._set_fault(f"setFMUstate failed ({type(e).__name__}: {e}), the previous state was kept")

    def _restore(self, state):
        if not isinstance(state, dict) or state.get("format") != STATE_FORMAT:
            raise ValueError("not a GearTransmission FMU state")
        if "invalid" in state:
            raise ValueError(state["invalid"])
        if state.get("version") != STATE_VERSION:
            raise ValueError(f"unsupported state version {state.get('version')!r} (this FMU reads version "
                             f"{STATE_VERSION})")
        if state.get("model") != MODEL_NAME or state.get("fmi") != self._fmi_version:
            raise ValueError(f"the state belongs to {state.get('model')!r} (FMI {state.get('fmi')}), not to "
                             f"{MODEL_NAME!r} (FMI {self._fmi_version})")
        values = state["values"]
        if set(values) != {v.name for v in VARIABLES if v.role != "output"}:
            raise ValueError("the state does not hold the variables of this FMU")
        start_time, time = float(state["start_time"]), float(state["time"])
        if not (math.isfinite(start_time) and math.isfinite(time)):
            raise ValueError(f"the state's time {time!r} is not finite")
        initialized, t_free = bool(state["initialized"]), bool(state["t_free"])
        error, fault = state["error"], state["fault"]
        if not all(x is None or isinstance(x, str) for x in (error, fault)):
            raise ValueError("corrupt FMU state: error fields")
        new_vals = list(self._vals)
        new_tau = self._tau.copy()
        for k, v in enumerate(VARIABLES):
            if v.role == "output":
                continue
            x = values[v.name]
            new_vals[k + self._vr_offset] = x
            if v.role == "input":
                new_tau[v.index] = float(x)
        stepper, key = None, None
        sst = state["stepper"]
        if sst is not None:
            old_vals = self._vals
            self._vals = new_vals
            try:
                gear, solver, tol, theta0, omega0, qs = self._settings()
            finally:
                self._vals = old_vals
            same = (self._stepper is not None and self._stepper_key is not None
                    and self._stepper_key[:3] == (tuple(gear.values()), solver, tol))
            if same:
                stepper, key = self._stepper, self._stepper_key
                backup = stepper.get_state()
                try:
                    stepper.set_state(sst)
                except Exception:
                    stepper.set_state(backup)
                    raise
            else:
                stepper = make_stepper(GearTrain(**gear), solver, tolerance=tol)
                stepper.set_state(sst)
                key = (tuple(gear.values()), solver, tol, theta0, omega0, qs, tuple(new_tau) if qs else None)
        # commit
        self._vals = new_vals
        self._tau[:] = new_tau
        self._start_time = start_time
        self._t_comm = time
        self._initialized = initialized
        self._error = error
        self._fault = fault
        self._t_free = t_free
        self._large = True       # recomputed by the next step
        self._stepper = stepper
        self._stepper_key = key
        self._dirty = stepper is None and self._error is None
        if stepper is None:
            self._vals[self._out_slice] = [0.0] * _N_OUT
        self._refresh()

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        return fmu_state_to_bytes(state, STATE_FORMAT)

    @staticmethod
    def _fmu_state_from_bytes(data):
        return fmu_state_from_bytes(data, STATE_FORMAT)
