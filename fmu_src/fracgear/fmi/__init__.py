"""FMI adapter shared by every Python FMU of the project (no physics here).

- :mod:`.variables`: the variable record :class:`Var`, unit tables, variables from parameter metadata;
- :mod:`.models`: the model specs :data:`GEAR`, :data:`DRIVE`, :data:`LOAD` (variable table, settings,
  start/step/outputs of each model);
- :mod:`.bindings`: what differs between FMI 2.0 and 3.0 (:data:`FMI2`, :data:`FMI3`);
- :mod:`.model_description`: the modelDescription.xml writer;
- :mod:`.state_codec`: exact, pickle-free FMU state bytes;
- :mod:`.slave`: the table-driven slave base :class:`Slave` with its lifecycle.

The slave scripts in ``fmu_src/`` combine :class:`Slave` with pythonfmu's base class and name a
spec and a binding. See docs/architecture.md and docs/fmu.md.
"""
from .bindings import FMI2, FMI3, Binding
from .model_description import model_description, to_bytes
from .models import DRIVE, GEAR, LOAD, ModelSpec, gear_variables
from .variables import Var

__all__ = ["Binding", "FMI2", "FMI3", "ModelSpec", "GEAR", "DRIVE", "LOAD", "Var", "gear_variables",
           "model_description", "to_bytes"]
