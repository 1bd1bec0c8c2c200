"""The modelDescription.xml of an FMU, written whole from a model spec and an FMI binding.

:func:`model_description` gives the XML tree; :func:`to_bytes` the file content as pythonfmu's
builder writes it (minidom pretty-print, UTF-8). The slaves return the tree from ``to_xml`` (so
pythonfmu adds nothing of its own); the native FMU's builder calls the same function with its own
model identifier, ``needs_execution_tool=False``, its source files and a restricted variable table.
"""
from __future__ import annotations

import datetime
from collections.abc import Iterable, Sequence
from xml.dom.minidom import parseString
from xml.etree.ElementTree import Element, SubElement, tostring

from .. import __version__
from .bindings import Binding
from .spec import ModelSpec
from .variables import BASE_UNITS, DISPLAY_UNITS, Var, units_used

AUTHOR = "fracgear"
LICENSE = "MIT"
LOG_CATEGORIES = (("logStatusWarning", "Warning"), ("logStatusDiscard", "Discard"), ("logStatusError", "Error"),
                  ("logStatusFatal", "Fatal"))


def fmt(x) -> str:
    """Exact text of a start/min/max value (repr round-trips doubles; 16 digits do not always)."""
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, float):
        return repr(x)
    return str(x)


def unit_definitions(variables: Iterable[Var]) -> Element:
    """UnitDefinitions of the units the variables use, with base units and display units."""
    root = Element("UnitDefinitions")
    for name in units_used(variables):
        u = SubElement(root, "Unit", name=name)
        if name in BASE_UNITS:
            SubElement(u, "BaseUnit", {k: str(e) for k, e in BASE_UNITS[name].items()})
        for dname, factor in DISPLAY_UNITS.get(name, ()):
            SubElement(u, "DisplayUnit", name=dname, factor=repr(factor))
    return root


def _attributes(v: Var, vr: int) -> dict:
    a = {"name": v.name, "valueReference": str(vr), "description": v.description,
         "causality": v.causality, "variability": v.variability}
    if v.role == "parameter":
        a["initial"] = "exact"
    elif v.role == "output":
        a["initial"] = "calculated"
    return a


def _type_attributes(v: Var) -> dict:
    a = {}
    if v.kind == "real":
        if v.unit:
            a["unit"] = v.unit
        if v.display_unit:
            a["displayUnit"] = v.display_unit
    number = int if v.kind == "integer" else float
    if v.minimum is not None:
        a["min"] = fmt(number(v.minimum))
    if v.maximum is not None:
        a["max"] = fmt(number(v.maximum))
    if v.start is not None and v.kind != "string":
        a["start"] = fmt(v.start)
    return a


def _model_variables(variables: Sequence[Var], binding: Binding) -> Element:
    root = Element("ModelVariables")
    if binding.time_vr is not None:
        SubElement(root, binding.types["real"], name="time", valueReference=str(binding.time_vr),
                   description="simulation time", causality="independent", variability="continuous", unit="s")
    for k, v in enumerate(variables):
        a = _attributes(v, k + binding.vr_offset)
        if binding.version == "2.0":
            t = _type_attributes(v)
            if v.kind == "string":
                t["start"] = str(v.start)
            SubElement(SubElement(root, "ScalarVariable", a), binding.types[v.kind], t)
        else:
            a.update(_type_attributes(v))
            el = SubElement(root, binding.types[v.kind], a)
            if v.kind == "string":
                SubElement(el, "Start", value=str(v.start))
    return root


def _model_structure(variables: Sequence[Var], binding: Binding, feedthrough: bool) -> Element:
    """Outputs (with their direct dependencies on the inputs) and InitialUnknowns (all outputs)."""
    root = Element("ModelStructure")
    if binding.version == "2.0":      # 1-based indices into ModelVariables
        ref = [str(k + 1) for k in range(len(variables))]
    else:
        ref = [str(k + binding.vr_offset) for k in range(len(variables))]
    inputs = " ".join(ref[k] for k, v in enumerate(variables) if v.role == "input") if feedthrough else ""
    outputs = [ref[k] for k, v in enumerate(variables) if v.role == "output"]
    if binding.version == "2.0":
        out, initial = SubElement(root, "Outputs"), SubElement(root, "InitialUnknowns")
        for r in outputs:
            SubElement(out, "Unknown", index=r, dependencies=inputs)
            SubElement(initial, "Unknown", index=r)
    else:
        for r in outputs:
            SubElement(root, "Output", valueReference=r, dependencies=inputs)
        for r in outputs:
            SubElement(root, "InitialUnknown", valueReference=r)
    return root


def model_description(spec: ModelSpec, binding: Binding, *, guid: str, generation_tool: str,
                      model_identifier: str | None = None, variables: Sequence[Var] | None = None,
                      needs_execution_tool: bool = True, source_files: Sequence[str] = (),
                      generated_at: datetime.datetime | None = None) -> Element:
    """The modelDescription of `spec` for `binding`'s FMI version.

    model_identifier: modelName and modelIdentifier (default ``spec.name``); variables: the table
    (default ``spec.variables``; value references follow its order); source_files: the C sources
    listed in FMI 2.0's ``<SourceFiles>`` (FMI 3.0 lists them in sources/buildDescription.xml, so
    they are refused here); generated_at: generationDateAndTime (default now, UTC).
    """
    if source_files and binding.version != "2.0":
        raise ValueError("FMI 3.0 lists source files in sources/buildDescription.xml, not in the modelDescription")
    variables = tuple(spec.variables if variables is None else variables)
    identifier = model_identifier or spec.name
    stamp = (generated_at or datetime.datetime.now(datetime.timezone.utc)).isoformat(timespec="seconds")
    root = Element("fmiModelDescription", {
        "fmiVersion": binding.version, "modelName": identifier, binding.token: str(guid),
        "generationTool": generation_tool, "generationDateAndTime": stamp,
        "variableNamingConvention": "structured", "description": spec.description, "author": AUTHOR,
        "license": LICENSE, "version": __version__})
    flags = {"needsExecutionTool": needs_execution_tool, "canHandleVariableCommunicationStepSize": True,
             "canInterpolateInputs": False, "canBeInstantiatedOnlyOncePerProcess": False,
             "canGetAndSetFMUstate": True, "canSerializeFMUstate": True, "canGetAndSetFMUState": True,
             "canSerializeFMUState": True, "canNotUseMemoryManagementFunctions": True}
    cs = SubElement(root, "CoSimulation", {name: identifier if name == "modelIdentifier" else fmt(flags[name])
                                           for name in binding.capabilities})
    if source_files:
        files = SubElement(cs, "SourceFiles")
        for name in source_files:
            SubElement(files, "File", name=name)
    root.append(unit_definitions(variables))
    categories = SubElement(root, "LogCategories")
    word = "fmi2" if binding.version == "2.0" else "fmi3"
    for name, status in LOG_CATEGORIES:
        SubElement(categories, "Category", name=name, description=f"Log messages with {word}{status} status.")
    SubElement(categories, "Category", name="logAll", description="Log all messages.")
    SubElement(root, "DefaultExperiment", startTime=fmt(spec.start_time), stopTime=fmt(spec.stop_time),
               stepSize=fmt(spec.step_size))
    root.append(_model_variables(variables, binding))
    root.append(_model_structure(variables, binding, spec.feedthrough))
    return root


def to_bytes(root: Element) -> bytes:
    """The modelDescription.xml file content, formatted as pythonfmu's builder writes it."""
    return parseString(tostring(root, "UTF-8")).toprettyxml(encoding="UTF-8")
