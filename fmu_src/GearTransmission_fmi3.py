"""GearTransmission_fmi3: FMI 3.0 co-simulation slave (pythonfmu3) over the fracgear library.

Same variables and behaviour as the FMI 2.0 slave ``GearTransmission`` (shared code in
``fracgear.fmi``), with Float64/Int32 types and the independent variable ``time`` at value
reference 0. Its own module name keeps it apart from the FMI 2.0 slave when both FMUs run in
one Python process. Built by ``python build_fmu.py``.
"""
from pythonfmu3 import Boolean, Fmi3Causality, Fmi3Initial, Fmi3Slave, Fmi3Status, Fmi3Variability, Float64, Int32, String
from pythonfmu3.fmi3slave import Fmi3StepResult

from fracgear.fmi import (FMI3_TIME_VR, FMI3_VR_OFFSET, Fmi3TypedAccess, GearTransmissionMixin,
                          finish_model_description)
from fracgear.pythonfmu_exit import release_interpreter_guard_at_exit

_CAUSALITY = {"parameter": Fmi3Causality.parameter, "input": Fmi3Causality.input, "output": Fmi3Causality.output}
_VARIABILITY = {"fixed": Fmi3Variability.fixed, "continuous": Fmi3Variability.continuous}
_TYPES = {"real": Float64, "integer": Int32, "boolean": Boolean, "string": String}
_STEP_OK = Fmi3StepResult()
_STEP_FAILED = {level: Fmi3StepResult(status=Fmi3Status(level)) for level in (2, 3)}


class GearTransmission_fmi3(GearTransmissionMixin, Fmi3TypedAccess, Fmi3Slave):
    """Two-stage gear transmission with fractional tooth coupling (FMI 3.0 co-simulation)."""

    _status = Fmi3Status
    _vr_offset = FMI3_VR_OFFSET
    _time_vr = FMI3_TIME_VR
    _fmi_version = "3.0"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        release_interpreter_guard_at_exit(self.resources)  # pythonfmu exit abort: fracgear.pythonfmu_exit
        self._setup_gear()

    def _register(self, v, vr, getter, setter):
        initial = {"parameter": Fmi3Initial.exact, "output": Fmi3Initial.calculated}.get(v.causality)
        kw = dict(causality=_CAUSALITY[v.causality], variability=_VARIABILITY[v.variability], initial=initial,
                  description=v.description, getter=getter, setter=setter)
        if v.kind == "real" and v.unit:
            kw["unit"] = v.unit
        var = _TYPES[v.kind](v.name, **kw)
        self.register_variable(var, nested=False)
        assert var.value_reference == vr, (v.name, var.value_reference, vr)

    def _register_time(self, vr, getter):
        var = Float64("time", causality=Fmi3Causality.independent, variability=Fmi3Variability.continuous,
                      description="simulation time", getter=getter, unit="s")
        self.register_variable(var, nested=False)
        assert var.value_reference == vr

    # do_step results: pythonfmu3 passes the status through (fmi3Discard / fmi3Error)
    @staticmethod
    def _step_ok():
        return _STEP_OK

    @staticmethod
    def _step_failed(level):
        return _STEP_FAILED[level]

    # fast getters/setters (get_float64, set_float64, ...): fracgear.fmi.Fmi3TypedAccess

    def to_xml(self, model_options=dict()):
        return finish_model_description(super().to_xml(model_options), "3.0")
