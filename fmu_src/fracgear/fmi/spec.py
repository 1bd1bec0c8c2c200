"""What the shared slave needs to know about a model: `ModelSpec` and its `Settings`."""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from .variables import Var, check_table


@dataclass(frozen=True)
class Settings:
    """Everything a model is started from: ``model`` (what the stepper is built for: parameters,
    solver, tolerance; a stepper state can only be restored into an equal one) and ``initial``
    (initial conditions)."""

    model: tuple
    initial: tuple = ()


@dataclass(frozen=True)
class Deferred:
    """Outputs computed only when read: ``values(state, inputs)`` -> their values, in the order of ``names``."""

    names: tuple[str, ...]
    values: Callable[[Any, list], list]


@dataclass(frozen=True)
class ModelSpec:
    """One model behind an FMU.

    ``settings(values)`` -> :class:`Settings` from the parameter values (a dict by name) and the
    inputs (``values["inputs"]``, a tuple); ``start(settings, t0)`` -> the model's time-stepping
    state object (ValueError when the settings are unusable), which has ``get_state()`` /
    ``set_state()``; ``step(state, t, h, inputs)`` advances it from t by h (ValueError: rejected,
    state unchanged); ``outputs(state, inputs)`` -> list of the values of the outputs, in index
    order, but for those of ``deferred``: groups of the last outputs, in order, which an importer
    seldom reads every step or which cost more than the step's own; each group's ``values(state,
    inputs)`` is called when an importer reads one of its outputs (NaN where the model does not compute
    them; the slave's finiteness checks of a step then leave them out).
    """

    name: str
    description: str
    variables: tuple[Var, ...]
    settings: Callable[[dict], Settings]
    start: Callable[[Settings, float], Any]
    step: Callable[[Any, float, float, list], None]
    outputs: Callable[[Any, list], list]
    feedthrough: bool                  # outputs depend directly on the current inputs
    stop_time: float
    step_size: float
    start_time: float = 0.0
    deferred: tuple[Deferred, ...] = ()

    def __post_init__(self):
        object.__setattr__(self, "variables", check_table(self.variables))

    def role(self, role: str) -> tuple[Var, ...]:
        return tuple(v for v in self.variables if v.role == role)


