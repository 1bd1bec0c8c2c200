"""Parameter metadata: one record per parameter or setting, the single source of its default, unit,
range and message (library, CLI, FMU variables and the native FMU's tables).

Three kinds of record, told apart by their ``kind``: :class:`Parameter` ("real" or "integer": a number
with a unit and a range), :class:`Switch` ("boolean") and :class:`Choice` ("string": one of a fixed
set). Each has ``name``, ``default``, ``description``, ``range_text()`` and ``check(value)``, which
returns the value in its type or raises ValueError naming the parameter, the value and the valid
range. :class:`ParameterRecord` and :func:`with_parameter_fields` turn a tuple of records into a
frozen, validated dataclass (the gear train, the drive, the load)."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar


@dataclass(frozen=True)
class Parameter:
    """Metadata of one numeric parameter (shared by the library, the CLI and the FMUs)."""

    name: str
    default: float
    unit: str
    description: str
    minimum: float
    maximum: float = math.inf
    min_inclusive: bool = False
    max_inclusive: bool = True
    integer: bool = False
    display_unit: str = ""      # unit an importer should show (FMI displayUnit), e.g. "deg" for "rad"

    @property
    def kind(self) -> str:
        return "integer" if self.integer else "real"

    @property
    def annotation(self) -> type:
        return int if self.integer else float

    def range_text(self) -> str:
        lo = "[" if self.min_inclusive else "("
        hi = "]" if (self.max_inclusive and math.isfinite(self.maximum)) else ")"
        kind = "integer in " if self.integer else ""
        return f"{kind}{lo}{self.minimum:g}, {self.maximum:g}{hi}"

    def check(self, value) -> float:
        """Return the value as float (int for teeth) or raise ValueError naming parameter, value and range."""
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"{self.name} = {value!r} is not a number; valid range {self.range_text()}") from None
        ok = math.isfinite(v)
        ok = ok and (v >= self.minimum if self.min_inclusive else v > self.minimum)
        ok = ok and (v <= self.maximum if self.max_inclusive else v < self.maximum)
        if self.integer:
            ok = ok and v == int(v)
        if not ok:
            raise ValueError(f"{self.name} = {value!r} is out of range; "
                             f"valid range {self.range_text()}{self.unit_text()}")
        return int(v) if self.integer else v

    def unit_text(self) -> str:
        """The unit after a value in messages, none for a dimensionless quantity (unit "1" or "")."""
        return "" if self.unit in ("", "1") else f" {self.unit}"


def with_parameter_fields(parameters):
    """Class decorator (apply below ``@dataclass``): one field per parameter, its default taken from
    the metadata, so that each default is stated once (the class's own fields follow); the
    metadata becomes the class attribute ``parameters``."""
    def decorate(cls):
        own = dict(cls.__dict__.get("__annotations__", {}))
        cls.__annotations__ = {**{p.name: p.annotation for p in parameters}, **own}
        for p in parameters:
            setattr(cls, p.name, p.default)
        cls.parameters = tuple(parameters)
        return cls
    return decorate


class ParameterRecord:
    """Base of the frozen parameter dataclasses (GearTrain, the machines): every field checked
    against its metadata (``parameters``), ``from_dict`` refusing unknown names, ``as_dict``."""

    parameters: ClassVar[tuple] = ()
    label: ClassVar[str] = ""           # what messages call the parameters (default: the class name)

    def __post_init__(self):
        for p in self.parameters:
            object.__setattr__(self, p.name, p.check(getattr(self, p.name)))

    @classmethod
    def from_dict(cls, values: dict):
        """Build from a mapping of parameter names (unknown names raise ValueError)."""
        known = [p.name for p in cls.parameters]
        unknown = set(values) - set(known)
        if unknown:
            raise ValueError(f"unknown {cls.label or cls.__name__} parameter(s): {', '.join(sorted(unknown))}; "
                             f"known: {', '.join(known)}")
        return cls(**values)

    def as_dict(self) -> dict:
        return {p.name: getattr(self, p.name) for p in self.parameters}


@dataclass(frozen=True)
class Switch:
    """Metadata of a Boolean setting."""

    name: str
    default: bool
    description: str
    unit: str = ""
    display_unit: str = ""
    annotation = bool
    kind: ClassVar[str] = "boolean"

    def range_text(self) -> str:
        return "true or false"

    def check(self, value) -> bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, (int, float)) and value in (0, 1):
            return bool(value)
        if isinstance(value, str) and value.strip().lower() in ("true", "false", "1", "0"):
            return value.strip().lower() in ("true", "1")
        raise ValueError(f"{self.name} = {value!r} is not a Boolean; valid values: true, false")


@dataclass(frozen=True)
class Choice:
    """Metadata of a string setting with a fixed set of values (the solver)."""

    name: str
    default: str
    options: tuple[str, ...]
    description: str
    kind: ClassVar[str] = "string"

    def range_text(self) -> str:
        return "one of " + ", ".join(self.options)

    def check(self, value) -> str:
        if value not in self.options:
            raise ValueError(f"{self.name} = {value!r} is unknown; valid values: {', '.join(self.options)}")
        return value


