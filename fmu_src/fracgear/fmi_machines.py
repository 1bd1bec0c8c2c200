"""FMI plumbing of the companion FMUs ``DriveMotor`` and ``LoadMachine`` (FMI 2.0, pythonfmu).

The gear's adapter (``fracgear.fmi``) is built around the gear's variable table; this module is
the same kind of adapter, generalised over a small :class:`MachineSpec` (model name, variable
table built from a machine's parameter metadata, how to build and step the model). It reuses
from ``fracgear.fmi`` the variable record :class:`~fracgear.fmi.Var`, the unit tables, the
modelDescription helpers (metadata, units, DefaultExperiment, variable attributes, FMI 2.0
sections), logging, variable registration, the typed getters/setters and the exact, pickle-free
state serialisation.

Machines are memory-light torque sources of one input, the shaft speed ``omega``, and one output,
the torque ``tau`` on that shaft (see ``fracgear.machines``). ``tau`` may depend directly on the
current ``omega`` (the load always; the drive when ``T_e`` = 0): the modelDescription declares
that dependency and the output is re-evaluated whenever the input is set (direct feed-through).

Behaviour (the same contract as the gear FMU):

- parameters are range-checked when set (warning) and validated when initialisation ends (an
  invalid set is logged with status Error and makes every ``doStep`` fail with ``fmi2Discard``,
  the only failure status pythonfmu 0.7.0 offers); setting a parameter after initialisation is
  ignored with an error message;
- a non-finite input or step size makes ``doStep`` return Discard, state unchanged;
- FMU state get/set and serialisation cover parameters, input, time and the machine's state;
  restoring a state and repeating the steps reproduces the outputs bit for bit;
- no exception escapes into pythonfmu (an exception there would make the instance Fatal).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Optional
from xml.etree.ElementTree import Element, SubElement

from . import __version__
from .fmi import (_FMI2_TYPES, AUTHOR, BASE_UNITS, LICENSE, Fmi2Registration, Fmi2TypedAccess, SlaveLoggingMixin,
                  Var, _common_attributes, _fmt, _number_attributes, default_experiment, fmu_state_from_bytes,
                  fmu_state_to_bytes, put_fmi2_sections, set_model_metadata)
from .fmi import unit_definitions as _unit_definitions
from .machines import (DRIVE_PARAMETERS, LOAD_PARAMETERS, DriveMotor, LoadMachine, Switch)

STATE_FORMAT = "fracgear-machine-fmu-state"
STATE_VERSION = 1

# units of the machines that the gear's table does not have
MACHINE_BASE_UNITS: dict[str, dict[str, int]] = {
    **BASE_UNITS,
    "Hz": {"s": -1},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1},
    "N.m/rad": {"kg": 1, "m": 2, "s": -2, "rad": -1},
    "N.m.s2/rad2": {"kg": 1, "m": 2, "rad": -2},
}

_STATUS_OK, _STATUS_WARNING, _STATUS_DISCARD, _STATUS_ERROR = 0, 1, 2, 3


# =================================================================================================
# variable tables
# =================================================================================================
def _parameter_var(p) -> Var:
    if isinstance(p, Switch):
        return Var(name=p.name, kind="boolean", role="parameter", description=p.description, start=p.default)
    return Var(name=p.name, kind="integer" if p.integer else "real", role="parameter",
               description=p.description, unit=None if p.integer else p.unit, start=p.default,
               minimum=p.minimum if math.isfinite(p.minimum) else None,
               maximum=p.maximum if math.isfinite(p.maximum) else None,
               display_unit="rpm" if p.unit == "rad/s" else None)


@dataclass(frozen=True)
class MachineSpec:
    """What the generic slave needs to know about one machine FMU.

    ``build(params)`` -> model (ValueError when invalid); ``stepper(model, t0)`` -> object with
    ``step(h, *inputs)``, ``time``, ``get_state()``/``set_state()``; ``outputs(stepper, inputs)``
    -> list of output values at the stepper's time for these inputs.
    """

    model_name: str
    description: str
    parameters: tuple
    inputs: tuple[Var, ...]
    outputs: tuple[Var, ...]
    build: Callable[[dict], Any]
    stepper: Callable[[Any, float], Any]
    evaluate: Callable[[Any, tuple], list]
    feedthrough: bool = True                       # outputs depend directly on the inputs
    stop_time: float = 0.1
    step_size: float = 1e-5
    variables: tuple[Var, ...] = field(init=False)

    def __post_init__(self):
        v = tuple(_parameter_var(p) for p in self.parameters) + tuple(self.inputs) + tuple(self.outputs)
        names = [x.name for x in v]
        assert len(set(names)) == len(names), "duplicate variable names"
        object.__setattr__(self, "variables", v)

    @property
    def parameter_checks(self) -> dict:
        return {p.name: p for p in self.parameters}


_OMEGA = Var("omega", "real", "input", "angular speed of the shaft the machine sits on, positive in its "
             "running direction", unit="rad/s", start=0.0, display_unit="rpm", index=0)


def _drive_stepper(model: DriveMotor, t0: float):
    st = model.stepper()
    st.time = t0
    return st


def _load_stepper(model: LoadMachine, t0: float):
    st = model.stepper()
    st.time = t0
    return st


DRIVE_SPEC = MachineSpec(
    model_name="DriveMotor",
    description=("Electric drive for the gear train: induction motor (Kloss characteristic) or DC shunt "
                 "motor, optional PI speed controller, torque limit and torque lag; input shaft speed, "
                 "output shaft torque"),
    parameters=DRIVE_PARAMETERS,
    inputs=(_OMEGA,),
    outputs=(Var("tau", "real", "output", "torque of the drive on its shaft, positive in the running "
                 "direction (driving)", unit="N.m", index=0),),
    build=lambda p: DriveMotor(**p),
    stepper=_drive_stepper,
    evaluate=lambda st, u: [st.torque(u[0])],
)

LOAD_SPEC = MachineSpec(
    model_name="LoadMachine",
    description=("Driven machine for the gear train: constant, linear and quadratic speed-dependent "
                 "resisting torque with a sine or impact (crusher) fluctuation; input shaft speed, "
                 "output shaft torque (negative when resisting)"),
    parameters=LOAD_PARAMETERS,
    inputs=(_OMEGA,),
    outputs=(Var("tau", "real", "output", "torque of the load on its shaft, positive in the running "
                 "direction (a resisting load is negative)", unit="N.m", index=0),),
    build=lambda p: LoadMachine(**p),
    stepper=_load_stepper,
    evaluate=lambda st, u: [st.torque(u[0])],
)


# =================================================================================================
# modelDescription
# =================================================================================================
def _units_used(spec: MachineSpec) -> list[str]:
    seen = []
    for v in spec.variables:
        if v.kind == "real" and v.unit and v.unit not in seen:
            seen.append(v.unit)
    return seen


def unit_definitions(spec: MachineSpec) -> Element:
    return _unit_definitions(_units_used(spec), MACHINE_BASE_UNITS)


def model_variables(spec: MachineSpec) -> Element:
    root = Element("ModelVariables")
    for vr, v in enumerate(spec.variables):
        sv = SubElement(root, "ScalarVariable", _common_attributes(v, vr))
        t = _number_attributes(v)
        if v.kind == "string" and v.start is not None:
            t["start"] = _fmt(v.start)
        SubElement(sv, _FMI2_TYPES[v.kind], t)
    return root


def model_structure(spec: MachineSpec) -> Element:
    root = Element("ModelStructure")
    outputs = SubElement(root, "Outputs")
    initial = SubElement(root, "InitialUnknowns")
    input_idx = " ".join(str(i + 1) for i, v in enumerate(spec.variables) if v.causality == "input")
    for i, v in enumerate(spec.variables):
        if v.causality == "output":
            SubElement(outputs, "Unknown", index=str(i + 1), dependencies=input_idx if spec.feedthrough else "")
            SubElement(initial, "Unknown", index=str(i + 1))   # depends on parameters and inputs
    return root


def finish_model_description(root: Element, spec: MachineSpec) -> Element:
    """Complete pythonfmu's modelDescription for a machine FMU (units, structure, capabilities)."""
    cs = set_model_metadata(root, spec.description)
    put_fmi2_sections(root, cs, unit_definitions(spec),
                      default_experiment(0.0, spec.stop_time, spec.step_size),
                      model_variables(spec), model_structure(spec))
    return root


# =================================================================================================
# the slave behaviour
# =================================================================================================
class MachineSlaveMixin(SlaveLoggingMixin, Fmi2Registration, Fmi2TypedAccess):
    """Behaviour of a machine slave; combine as ``class X(MachineSlaveMixin, Fmi2Slave)``.

    The concrete class sets ``_spec`` (a :class:`MachineSpec`) and ``_status`` (Fmi2Status);
    ``_register(var, vr, getter, setter)`` comes from :class:`~fracgear.fmi.Fmi2Registration`.
    """

    _spec: MachineSpec = None
    _status = None
    _printf_logger = True        # FMI 2.0 loggers format printf-style

    def _setup_machine(self):
        spec = self._spec
        self.modelName = spec.model_name
        self.description = spec.description
        self.author = AUTHOR
        self.license = LICENSE
        self.version = __version__
        self._vars = spec.variables
        self._checks = spec.parameter_checks
        self._vals = [v.start if v.role != "output" else 0.0 for v in self._vars]
        self._kind = [v.kind for v in self._vars]
        self._input_vrs = tuple(vr for vr, v in enumerate(self._vars) if v.role == "input")
        self._output_vrs = tuple(vr for vr, v in enumerate(self._vars) if v.role == "output")
        self._param_vrs = tuple(vr for vr, v in enumerate(self._vars) if v.role == "parameter")
        self._is_input = frozenset(self._input_vrs)
        self._is_output = frozenset(self._output_vrs)
        self._by_kind = {k: frozenset(vr for vr, kk in enumerate(self._kind) if kk == k)
                         for k in ("real", "integer", "boolean", "string")}
        self._real_vrs, self._int_vrs, self._bool_vrs, self._str_vrs = (
            self._by_kind[k] for k in ("real", "integer", "boolean", "string"))
        self._start_time = 0.0
        self._model = None
        self._model_key = None
        self._stepper = None
        self._error: Optional[str] = None
        self._init_mode = False
        self._initialized = False
        self._fresh = False          # output values in _vals are up to date
        for vr, v in enumerate(self._vars):
            self._register(v, vr, self._make_getter(vr), None if v.role == "output" else self._make_setter(vr))

    def _make_getter(self, vr):
        return lambda: self._get_values((vr,), self._by_kind[self._kind[vr]], self._kind[vr], None)[0]

    def _make_setter(self, vr):
        return lambda value: self._set_values((vr,), (value,), self._kind[vr])

    # --- values ----------------------------------------------------------------------------------
    def _params(self) -> dict:
        return {self._vars[vr].name: self._vals[vr] for vr in self._param_vrs}

    def _inputs(self) -> tuple:
        return tuple(self._vals[vr] for vr in self._input_vrs)

    def _evaluate(self):
        """Refresh the outputs from the stepper (at its time, for the current inputs)."""
        self._fresh = True
        st = self._stepper
        if st is None and not self._initialized:
            self._prepare()
            st = self._stepper
        if st is None:
            return
        try:
            inputs = self._inputs()
            if all(math.isfinite(x) for x in inputs):
                for vr, y in zip(self._output_vrs, self._spec.evaluate(st, inputs)):
                    self._vals[vr] = float(y)
            else:
                for vr in self._output_vrs:
                    self._vals[vr] = math.nan
        except Exception as e:  # noqa: BLE001
            self._log(f"output evaluation failed: {type(e).__name__}: {e}", _STATUS_ERROR)

    def _get_values(self, vrs, allowed, kind, default):
        if not self._fresh and not self._is_output.isdisjoint(vrs):
            self._evaluate()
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
        for vr, x in zip(vrs, values):
            if vr in self._is_input and kind == "real":
                try:
                    x = float(x)
                except (TypeError, ValueError):
                    self._log(f"{self._vars[vr].name} = {x!r} is not a number; ignored", _STATUS_ERROR)
                    continue
                if x != self._vals[vr] or not self._fresh:
                    self._vals[vr] = x       # non-finite values are rejected by do_step
                    self._fresh = False
                continue
            self._set_parameter(vr, x, kind)

    def _set_parameter(self, vr, x, kind):
        if not (0 <= vr < len(self._vars)) or self._kind[vr] != kind:
            self._log(f"set {kind}: value reference {vr} is not a settable {kind} variable; ignored", _STATUS_ERROR)
            return
        v = self._vars[vr]
        if v.role == "output":
            self._log(f"{v.name} is an output and cannot be set; ignored", _STATUS_ERROR)
            return
        if self._initialized:
            self._log(f"{v.name} is a fixed parameter and cannot be changed after initialisation "
                      f"(value {x!r} ignored)", _STATUS_ERROR)
            return
        try:
            x = {"real": float, "integer": int, "boolean": bool, "string": str}[kind](x)
        except (TypeError, ValueError):
            self._log(f"{v.name} = {x!r} is not a {kind}; ignored", _STATUS_ERROR)
            return
        try:
            self._checks[v.name].check(x)
        except ValueError as e:
            self._log(f"{e} (initialisation will fail unless it is corrected)", _STATUS_WARNING)
        self._vals[vr] = x
        self._fresh = False

    # --- initialisation ------------------------------------------------------------------------
    def _prepare(self) -> bool:
        """Build model and stepper from the current parameters (errors are logged, not raised)."""
        params = self._params()
        key = tuple(params.values())
        if key == self._model_key and (self._stepper is not None or self._error is not None):
            return self._stepper is not None
        self._model_key = key
        self._model = self._stepper = None
        try:
            model = self._spec.build(params)
            stepper = self._spec.stepper(model, self._start_time)
        except ValueError as e:
            self._error = f"invalid parameters: {e}"
            self._log(self._error, _STATUS_ERROR)
            return False
        except Exception as e:  # noqa: BLE001 - nothing may escape into pythonfmu
            self._error = f"invalid parameters: {type(e).__name__}: {e}"
            self._log(self._error, _STATUS_ERROR)
            return False
        self._model, self._stepper, self._error = model, stepper, None
        return True

    # --- FMI callbacks -------------------------------------------------------------------------
    def setup_experiment(self, start_time=0.0, *args, **kwargs):
        try:
            t = float(start_time)
            if math.isfinite(t):
                self._start_time = t
                self._model_key = None     # the stepper starts at the start time
        except (TypeError, ValueError):
            pass

    def enter_initialization_mode(self, *args, **kwargs):
        self._init_mode = True

    def exit_initialization_mode(self):
        self._init_mode = False
        self._prepare()
        if self._stepper is not None:
            self._stepper.time = self._start_time
        self._initialized = True
        self._fresh = False

    def terminate(self):
        pass

    def do_step(self, current_time, step_size):
        st = self._stepper
        if st is None or not self._initialized:
            self._log("doStep called before initialisation" if not self._initialized
                      else f"cannot step: {self._error}", _STATUS_ERROR)
            return False
        try:
            st.step(step_size, *self._inputs())
            st.time = float(current_time) + float(step_size)   # the importer's clock
        except ValueError as e:
            self._log(f"doStep(t = {current_time!r}, h = {step_size!r}) rejected, state unchanged: {e}",
                      _STATUS_DISCARD)
            return False
        except Exception as e:  # noqa: BLE001
            self._log(f"doStep(t = {current_time!r}, h = {step_size!r}) failed: {type(e).__name__}: {e}",
                      _STATUS_ERROR)
            return False
        self._fresh = False
        return True

    # fast typed access (get_real, set_real, ...): from fracgear.fmi.Fmi2TypedAccess

    # --- FMU state -----------------------------------------------------------------------------
    def _get_fmu_state(self):
        try:
            st = self._stepper
            return {
                "format": STATE_FORMAT, "version": STATE_VERSION, "model": self._spec.model_name,
                "values": {v.name: self._vals[vr] for vr, v in enumerate(self._vars) if v.role != "output"},
                "start_time": self._start_time,
                "initialized": self._initialized,
                "error": self._error,
                "stepper": None if st is None else st.get_state(),
            }
        except Exception as e:  # noqa: BLE001
            self._log(f"getFMUstate failed: {type(e).__name__}: {e}", _STATUS_ERROR)
            return {"format": STATE_FORMAT, "invalid": f"getFMUstate failed: {e}"}

    def _set_fmu_state(self, state):
        try:
            self._restore(state)
        except Exception as e:  # noqa: BLE001
            self._log(f"setFMUstate failed, state unchanged: {type(e).__name__}: {e}", _STATUS_ERROR)

    def _restore(self, state):
        if not isinstance(state, dict) or state.get("format") != STATE_FORMAT:
            raise ValueError(f"not a {self._spec.model_name} FMU state")
        if "invalid" in state:
            raise ValueError(state["invalid"])
        if state.get("version") != STATE_VERSION or state.get("model") != self._spec.model_name:
            raise ValueError(f"state of another model or version ({state.get('model')!r}, "
                             f"version {state.get('version')!r})")
        values = state["values"]
        new_vals = list(self._vals)
        for vr, v in enumerate(self._vars):
            if v.role != "output":
                new_vals[vr] = values[v.name]
        params = {self._vars[vr].name: new_vals[vr] for vr in self._param_vrs}
        key = tuple(params.values())
        model, stepper = self._model, None
        if state["stepper"] is not None:
            if key != self._model_key or model is None:
                model = self._spec.build(params)
            stepper = self._spec.stepper(model, float(state["start_time"]))
            stepper.set_state(state["stepper"])
        else:
            model, key = None, None
        # commit
        self._vals = new_vals
        self._start_time = float(state["start_time"])
        self._initialized = bool(state["initialized"])
        self._error = state["error"]
        self._model, self._model_key, self._stepper = model, key, stepper
        self._fresh = False

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        return fmu_state_to_bytes(state, STATE_FORMAT)

    @staticmethod
    def _fmu_state_from_bytes(data):
        return fmu_state_from_bytes(data, STATE_FORMAT)
