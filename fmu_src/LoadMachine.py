"""LoadMachine: the driven machine (fracgear.machines.LoadTorque) as an FMI 2.0 co-simulation FMU (pythonfmu).

All behaviour is the shared slave ``fracgear.fmi.slave.Slave`` driven by the model spec
``fracgear.fmi.models.LOAD``: input the shaft speed ``omega`` (rad/s), output the torque ``tau``
(N.m) on that shaft. Built by ``python build_fmu.py``.
"""
from pythonfmu import Fmi2Slave

from fracgear.fmi import LOAD, FMI2
from fracgear.fmi.slave import Slave
from fracgear.pythonfmu_exit import release_interpreter_guard_at_exit


class LoadMachine(Slave, Fmi2Slave):
    """Load machine: mean, speed-dependent and fluctuating resisting torque (FMI 2.0 co-simulation)."""

    spec, binding = LOAD, FMI2

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        release_interpreter_guard_at_exit(self.resources)  # pythonfmu exit abort: fracgear.pythonfmu_exit
