"""DriveMotor: the electric drive (fracgear.machines.ElectricDrive) as an FMI 2.0 co-simulation FMU (pythonfmu).

All behaviour is the shared slave ``fracgear.fmi.slave.Slave`` driven by the model spec
``fracgear.fmi.models.DRIVE``: input the shaft speed ``omega`` (rad/s), output the torque ``tau``
(N.m) on that shaft. Built by ``python build_fmu.py``.
"""
from pythonfmu import Fmi2Slave

from fracgear.fmi import DRIVE, FMI2
from fracgear.fmi.slave import Slave
from fracgear.pythonfmu_exit import release_interpreter_guard_at_exit


class DriveMotor(Slave, Fmi2Slave):
    """Electric drive: Kloss or DC characteristic, optional PI speed control (FMI 2.0 co-simulation)."""

    spec, binding = DRIVE, FMI2

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        release_interpreter_guard_at_exit(self.resources)  # pythonfmu exit abort: fracgear.pythonfmu_exit
