"""GearTransmission_fmi3: the gear train as an FMI 3.0 co-simulation FMU (pythonfmu3).

The variables and behaviour of ``GearTransmission`` with the FMI 3.0 binding: Float64/Int32
types and the independent variable ``time`` at value reference 0. Its own module name keeps it
apart from the FMI 2.0 slave when both FMUs run in one Python process.
"""
from fracgear.fmi.pythonfmu_compat import missing_runtime, release_interpreter_guard_at_exit

try:
    from pythonfmu3 import Fmi3Slave

    from fracgear.fmi.bindings import FMI3
    from fracgear.fmi.gear import GEAR
    from fracgear.fmi.slave import Slave
except ImportError as error:   # a package missing in the importer's Python: instantiate says which and how to install
    Slave, Fmi3Slave, GEAR, FMI3 = missing_runtime(error, "Fmi3Slave")


class GearTransmission_fmi3(Slave, Fmi3Slave):
    """Two-stage gear transmission with fractional tooth coupling (FMI 3.0 co-simulation)."""

    spec, binding = GEAR, FMI3

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        release_interpreter_guard_at_exit(self.resources)  # pythonfmu exit abort: fracgear.fmi.pythonfmu_compat
