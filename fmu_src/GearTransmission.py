"""GearTransmission: FMI 2.0 co-simulation slave (pythonfmu) over the fracgear library.

A thin adapter: the variable table, checks, stepping, logging and FMU state handling live in
``fracgear.fmi`` (shared with the FMI 3.0 slave ``GearTransmission_fmi3``); the physics and
numerics in ``fracgear``. Built by ``python build_fmu.py``.
"""
import math

from pythonfmu import Boolean, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status

from fracgear.fmi import GearTransmissionMixin, finish_model_description

_CAUSALITY = {"parameter": Fmi2Causality.parameter, "input": Fmi2Causality.input, "output": Fmi2Causality.output}
_VARIABILITY = {"fixed": Fmi2Variability.fixed, "continuous": Fmi2Variability.continuous}
_TYPES = {"real": Real, "integer": Integer, "boolean": Boolean, "string": String}


class GearTransmission(GearTransmissionMixin, Fmi2Slave):
    """Two-stage gear transmission with fractional tooth coupling (FMI 2.0 co-simulation)."""

    _status = Fmi2Status
    _printf_logger = True
    _vr_offset = 0
    _time_vr = None
    _fmi_version = "2.0"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._setup_gear()

    def _register(self, v, vr, getter, setter):
        initial = {"parameter": Fmi2Initial.exact, "output": Fmi2Initial.calculated}.get(v.causality)
        var = _TYPES[v.kind](v.name, causality=_CAUSALITY[v.causality], variability=_VARIABILITY[v.variability],
                             initial=initial, description=v.description, getter=getter, setter=setter)
        self.register_variable(var, nested=False)
        assert var.value_reference == vr, (v.name, var.value_reference, vr)

    def _register_time(self, vr, getter):  # FMI 2.0 has no independent variable in ModelVariables
        raise NotImplementedError

    # do_step results: pythonfmu maps False to fmi2Discard (the only failure status it offers)
    @staticmethod
    def _step_ok():
        return True

    @staticmethod
    def _step_failed(level):
        return False

    # fast getters/setters (no per-variable Python callbacks)
    def get_real(self, vrs):
        return self._get_values(vrs, self._real_vrs, "real", math.nan)

    def get_integer(self, vrs):
        return self._get_values(vrs, self._int_vrs, "integer", 0)

    def get_boolean(self, vrs):
        return self._get_values(vrs, self._bool_vrs, "boolean", False)

    def get_string(self, vrs):
        return self._get_values(vrs, self._str_vrs, "string", "")

    def set_real(self, vrs, values):
        self._set_values(vrs, values, "real")

    def set_integer(self, vrs, values):
        self._set_values(vrs, values, "integer")

    def set_boolean(self, vrs, values):
        self._set_values(vrs, values, "boolean")

    def set_string(self, vrs, values):
        self._set_values(vrs, values, "string")

    def to_xml(self, model_options=dict()):
        return finish_model_description(super().to_xml(model_options), "2.0")
