"""fracgear: two-stage gear train with fractional Kelvin–Voigt tooth coupling.

Layers (docs/architecture.md): `parameters` (metadata), `model` (physics), `solvers` (stepping),
`simulation` (the library driver), `fmi` (the FMU adapter), `tooling` (CLI, figures, sweeps, native
build, fmpy driver; never bundled into an FMU). The public names below are imported on first use, so
that an FMU that needs only a part of the package (a machine model needs neither scipy nor mpmath)
loads only that part.
"""
from __future__ import annotations

import importlib

__version__ = "0.1.0"

_PUBLIC = {   # name -> module that defines it (relative: an FMU carries the package under another name)
    "GearTrain": ".model.train",
    "PARAMETERS": ".model.train",
    "simulate": ".simulation",
    "Result": ".simulation",
    "make_stepper": ".solvers",
    "SOLVERS": ".solvers",
    "sweep": ".tooling.sweep",
}
_MODULES = {"series": ".solvers.series"}   # public modules reachable as attributes
__all__ = [*_PUBLIC, *_MODULES, "__version__"]


def __getattr__(name: str):
    if name in _PUBLIC:
        value = getattr(importlib.import_module(_PUBLIC[name], __name__), name)
    elif name in _MODULES:
        value = importlib.import_module(_MODULES[name], __name__)
    else:
        raise AttributeError(f"module 'fracgear' has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
