"""LoadMachine: the driven machine (fracgear.model.machines.LoadTorque) as an FMI 2.0 FMU (pythonfmu).

The shared slave over the model spec ``LOAD``: input the shaft speed ``omega`` (rad/s), output
the load torque ``tau`` (N.m, negative when it resists).
"""
from fracgear.fmi.pythonfmu_compat import missing_runtime, release_interpreter_guard_at_exit

try:
    from pythonfmu import Fmi2Slave

    from fracgear.fmi.bindings import FMI2
    from fracgear.fmi.machines import LOAD
    from fracgear.fmi.slave import Slave
except ImportError as error:   # a package missing in the importer's Python: instantiate says which and how to install
    Slave, Fmi2Slave, LOAD, FMI2 = missing_runtime(error, "Fmi2Slave")


class LoadMachine(Slave, Fmi2Slave):
    """Load machine: mean, speed-dependent and fluctuating resisting torque (FMI 2.0 co-simulation)."""

    spec, binding = LOAD, FMI2

    def __init__(self, **kwargs):   # (pythonfmu 0.7.0 crashes on a second instance of a class without one)
        super().__init__(**kwargs)
        release_interpreter_guard_at_exit(self.resources)  # pythonfmu exit abort: fracgear.fmi.pythonfmu_compat
