"""GearTransmission: the gear train as an FMI 2.0 co-simulation FMU (pythonfmu).

The shared slave ``fracgear.fmi.slave.Slave`` driven by the model spec ``GEAR`` and the FMI 2.0
binding (fmu_src/README.md). Built by ``python build_fmu.py``.
"""
from fracgear.fmi.pythonfmu_compat import missing_runtime, release_interpreter_guard_at_exit

try:
    from pythonfmu import Fmi2Slave

    from fracgear.fmi.bindings import FMI2
    from fracgear.fmi.gear import GEAR
    from fracgear.fmi.slave import Slave
except ImportError as error:   # a package missing in the importer's Python: instantiate says which and how to install
    Slave, Fmi2Slave, GEAR, FMI2 = missing_runtime(error, "Fmi2Slave")


class GearTransmission(Slave, Fmi2Slave):
    """Two-stage gear transmission with fractional tooth coupling (FMI 2.0 co-simulation)."""

    spec, binding = GEAR, FMI2

    def __init__(self, **kwargs):   # (pythonfmu 0.7.0 crashes on a second instance of a class without one)
        super().__init__(**kwargs)
        release_interpreter_guard_at_exit(self.resources)  # pythonfmu exit abort: fracgear.fmi.pythonfmu_compat
