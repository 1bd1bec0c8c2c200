"""DriveMotor: FMI 2.0 co-simulation slave (pythonfmu) of the electric drive in ``fracgear.machines``.

A thin adapter: the variable table, checks, stepping, logging and FMU state handling live in
``fracgear.fmi_machines`` (shared with ``LoadMachine``); the physics in ``fracgear.machines``.
Input the shaft speed ``omega`` (rad/s), output the drive torque ``tau`` (N.m). Built by
``python build_fmu.py``.
"""
from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Status

from fracgear.fmi_machines import DRIVE_SPEC, MachineSlaveMixin, finish_model_description
from fracgear.pythonfmu_exit import release_interpreter_guard_at_exit


class DriveMotor(MachineSlaveMixin, Fmi2Slave):
    """Electric drive: Kloss or DC characteristic, optional PI speed control (FMI 2.0 co-simulation)."""

    _spec = DRIVE_SPEC
    _status = Fmi2Status

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        release_interpreter_guard_at_exit(self.resources)  # pythonfmu exit abort: fracgear.pythonfmu_exit
        self._setup_machine()

    def to_xml(self, model_options=dict()):
        return finish_model_description(super().to_xml(model_options), self._spec)
