"""GearTransmission: FMI 2.0 co-simulation slave (pythonfmu) over the fracgear library.

A thin adapter: the variable table, checks, stepping, logging and FMU state handling live in
``fracgear.fmi`` (shared with the FMI 3.0 slave ``GearTransmission_fmi3``); the physics and
numerics in ``fracgear``. Built by ``python build_fmu.py``.
"""
from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Status

from fracgear.fmi import Fmi2Registration, Fmi2TypedAccess, GearTransmissionMixin, finish_model_description
from fracgear.pythonfmu_exit import release_interpreter_guard_at_exit


class GearTransmission(GearTransmissionMixin, Fmi2Registration, Fmi2TypedAccess, Fmi2Slave):
    """Two-stage gear transmission with fractional tooth coupling (FMI 2.0 co-simulation)."""

    _status = Fmi2Status
    _printf_logger = True
    _vr_offset = 0
    _time_vr = None
    _fmi_version = "2.0"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        release_interpreter_guard_at_exit(self.resources)  # pythonfmu exit abort: fracgear.pythonfmu_exit
        self._setup_gear()

    def _register_time(self, vr, getter):  # FMI 2.0 has no independent variable in ModelVariables
        raise NotImplementedError

    # do_step results: pythonfmu maps False to fmi2Discard (the only failure status it offers)
    @staticmethod
    def _step_ok():
        return True

    @staticmethod
    def _step_failed(level):
        return False

    # fast getters/setters (get_real, set_real, ...): fracgear.fmi.Fmi2TypedAccess

    def to_xml(self, model_options=dict()):
        return finish_model_description(super().to_xml(model_options), "2.0")
