"""fracgear: two-stage gear train with fractional Kelvin-Voigt tooth coupling.

The physics is in `train` (GearTrain), the numerics in `series`, `kernels` and `steppers`,
the driver in `simulate`, parameter studies on Dask in `sweep`; the FMI slave classes live next to this package in fmu_src/.
"""
__version__ = "0.1.0"

from .simulate import Result, simulate
from .steppers import SOLVERS, make_stepper
from .sweep import sweep
from .train import PARAMETERS, GearTrain

__all__ = ["GearTrain", "PARAMETERS", "simulate", "Result", "make_stepper", "SOLVERS", "sweep", "__version__"]
