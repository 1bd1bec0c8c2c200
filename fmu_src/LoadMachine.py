"""LoadMachine: FMI 2.0 co-simulation slave (pythonfmu) of the driven machine in ``fracgear.machines``.

A thin adapter: the variable table, checks, stepping, logging and FMU state handling live in
``fracgear.fmi_machines`` (shared with ``DriveMotor``); the physics in ``fracgear.machines``.
Input the shaft speed ``omega`` (rad/s), output the load torque ``tau`` (N.m, negative when it
resists). Built by ``python build_fmu.py``.
"""
from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Status

from fracgear.fmi_machines import LOAD_SPEC, MachineSlaveMixin, finish_model_description
from fracgear.pythonfmu_exit import release_interpreter_guard_at_exit


class LoadMachine(MachineSlaveMixin, Fmi2Slave):
    """Load machine: mean, speed-dependent and fluctuating resisting torque (FMI 2.0 co-simulation)."""

    _spec = LOAD_SPEC
    _status = Fmi2Status

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        release_interpreter_guard_at_exit(self.resources)  # pythonfmu exit abort: fracgear.pythonfmu_exit
        self._setup_machine()

    def to_xml(self, model_options=dict()):
        return finish_model_description(super().to_xml(model_options), self._spec)
