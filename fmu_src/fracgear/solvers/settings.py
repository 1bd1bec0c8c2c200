"""The solver settings: each default and range stated once (make_stepper, simulate and the FMUs' variables)."""
from __future__ import annotations

from ..parameters import Parameter

TOLERANCE = Parameter("tolerance", 1e-6, "1", "target relative accuracy of the memory solver's fractional kernel",
                      minimum=1e-12, maximum=1e-2, min_inclusive=True)
EVENT_TOLERANCE = Parameter("event_tolerance", 1e-15, "s", "largest error in the time of a mesh event (contact opens "
                            "or closes, force limit engages or releases, stiffness level changes) inside a step: the "
                            "root finder's bracket on the event time", minimum=1e-15, maximum=1e-3, min_inclusive=True)
STEPS_PER_MESH_CYCLE = Parameter("steps_per_mesh_cycle", 32, "1", "least number of internal steps per mesh cycle "
                                 "when the mesh has a stiffness wave or a transmission error", minimum=1,
                                 maximum=4096, min_inclusive=True, integer=True)
