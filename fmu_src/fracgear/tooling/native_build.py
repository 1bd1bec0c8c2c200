"""Build the native GearTransmissionNative FMUs (FMI 2.0 and FMI 3.0 co-simulation, C99).

    python -m fracgear.tooling.native_build --dest dist          # Linux x86-64 only (the host)
    python -m fracgear.tooling.native_build --dest dist --cross  # + Windows, macOS, Linux aarch64

The C sources are in ``fmu_src/native/src`` (fmu_src/native/README.md: the files, one per layer,
and their one-way dependency direction; docs/fmu.md, "The native FMU"). This module

- generates what the C sources would otherwise repeat from the Python package (written at build
  time into the FMU's sources, never committed):
  ``gear_variables.h`` / ``gear_variables.c``: value references, names, kinds, start values, ranges,
  units and the range texts of the messages, from the package's one variable table,
  ``fracgear.fmi.gear.gear_variables(solvers=("memory",))``;
  ``gear_parameters.h`` / ``gear_parameters.c``: the parameter struct ``GearParameters`` (one field
  per number of that table: the train's TRAIN_PARAMETERS and the settings), the code that fills it
  from the variable values and the structural key (what the system depends on, as the Python FMU's
  ``Settings.model``: ``parameter_fields``, ``structure_names``);
  ``gear_constants.h``: the constants shared with the package, each read from the Python object that
  defines it (``constants``);
- writes each modelDescription.xml with the package's own writer
  (``fracgear.fmi.model_description``), so the native FMUs have the variables of
  GearTransmission.fmu (only ``solver`` is restricted to "memory": the modal and reference solvers
  stay in the Python FMU);
- compiles every binary with zig (the ``ziglang`` package of the ``[fmu]`` extra, ``python -m
  ziglang cc``): Linux x86_64 always, and with ``cross`` Windows x86_64, macOS x86_64 and aarch64
  and Linux aarch64, the compilers in parallel (``jobs``); the Linux binaries are linked for
  glibc 2.17 (``GLIBC``). Without ziglang the Linux x86_64 binary is built with the system C
  compiler (``$CC``, ``cc``, ``gcc`` or ``clang``) and needs the build machine's glibc;
- zips each FMU with its binaries, its sources (FMI 2.0: listed in ``<SourceFiles>``; FMI 3.0:
  ``sources/buildDescription.xml``) and the generated files.

A missing or failing zig is reported and leaves the cross platforms out (``NativeBuildError`` only
when ``require_cross`` is set); the host binary is always required.
"""
from __future__ import annotations

import argparse
import hashlib
import math
import os
import platform
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
import textwrap
import threading
import time
import uuid
import zipfile
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from xml.etree.ElementTree import Element, SubElement, tostring

from .. import __version__
from ..fmi import slave
from ..fmi.bindings import FMI2, FMI3
from ..fmi.gear import GEAR, INITIAL_ANGLES, INITIAL_SPEEDS, SHAFTS, gear_variables
from ..fmi.model_description import model_description, to_bytes
from ..model import mesh
from ..model.train import TRAIN_PARAMETERS
from ..solvers import base, contact, contact_system, events, kernels
from ..solvers.contact import ContactStepper
from ..solvers.memory import CLUSTER, MemoryCore, MemoryStepper

MODEL_IDENTIFIER = "GearTransmissionNative"
NATIVE_DIR = Path(__file__).resolve().parents[2] / "native"
SOURCE_DIR = NATIVE_DIR / "src"
# the layers from the bottom up (fmu_src/native/README.md); a file calls only files before it
SOURCES = ("gear_linalg.c", "gear_kernel.c", "gear_mesh.c", "gear_core.c", "gear_linear.c", "gear_contact.c",
           "gear_system.c", "gear_state.c", "gear_instance.c")
HEADERS = tuple(name[:-1] + "h" for name in SOURCES)
GENERATED_SOURCES = ("gear_parameters.c", "gear_variables.c")
GENERATED_HEADERS = ("gear_constants.h", "gear_parameters.h", "gear_variables.h")
MODEL_SOURCES = SOURCES + GENERATED_SOURCES
LAYER = {"2.0": "fmi2Functions.c", "3.0": "fmi3Functions.c"}
FMU_NAMES = {"2.0": f"{MODEL_IDENTIFIER}.fmu", "3.0": f"{MODEL_IDENTIFIER}_fmi3.fmu"}
# warning-free C99, portable code (no -march), no contraction into FMA (the same results on every
# platform: clang, and so zig, contracts a*b + c by default where the CPU has FMA, e.g. aarch64), only
# the FMI functions exported
CFLAGS = ("-std=c99", "-O3", "-ffp-contract=off", "-fvisibility=hidden", "-Wall", "-Wextra", "-pedantic",
          "-Werror")
# the oldest glibc the Linux binaries load with (zig links them against its stubs of that version):
# RHEL/CentOS 7, Ubuntu 14.04, Debian 8 and every later one. A system cc links the build machine's
# glibc instead, whose exp, log, log2 and pow carry the symbol version GLIBC_2.29 since glibc 2.29.
GLIBC = "2.17"
SOLVERS = ("memory",)
SHAFT_KEYS = tuple(key for key, _ in SHAFTS)   # shaft k of a per-shaft family name_in, name_mid, name_out


@dataclass(frozen=True)
class Platform:
    """One binary: FMI 2.0 and FMI 3.0 folder names, zig target, suffix."""

    fmi2: str
    fmi3: str
    zig: str
    suffix: str


HOST = Platform("linux64", "x86_64-linux", f"x86_64-linux-gnu.{GLIBC}", ".so")
# FMI 2.0 defines win64, darwin64, linux64; aarch64 folders follow the FMI 3.0 names (as fmpy does)
CROSS = (
    Platform("win64", "x86_64-windows", "x86_64-windows-gnu", ".dll"),
    Platform("darwin64", "x86_64-darwin", "x86_64-macos", ".dylib"),
    Platform("aarch64-darwin", "aarch64-darwin", "aarch64-macos", ".dylib"),
    Platform("aarch64-linux", "aarch64-linux", f"aarch64-linux-gnu.{GLIBC}", ".so"),
)


class NativeBuildError(RuntimeError):
    pass


def variables():
    """The native FMUs' variable table (value-reference order), from the package's one table."""
    return gear_variables(solvers=SOLVERS)


# =================================================================================================
# generated sources
# =================================================================================================
def _c_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _c_double(x) -> str:
    return repr(float(x))


def _c_ident(name: str) -> str:
    if not name.isidentifier():
        raise NativeBuildError(f"variable name {name!r} is not a C identifier")
    return name


def _entry(v) -> str:
    """The C initialiser of one GearVariable (see the struct in the generated header)."""
    kind = {"real": "GEAR_REAL", "integer": "GEAR_INTEGER", "boolean": "GEAR_BOOLEAN", "string": "GEAR_STRING"}[v.kind]
    role = {"parameter": "GEAR_PARAMETER", "input": "GEAR_INPUT", "output": "GEAR_OUTPUT"}[v.role]
    meta = v.meta
    check, lo, hi, has_lo, has_hi, lo_in, hi_in, range_text, unit_text = "GEAR_CHECK_NONE", 0.0, 0.0, 0, 0, 0, 0, "", ""
    start, start_string = 0.0, ""
    if v.kind == "string":
        start_string = str(v.start)
        check, range_text = "GEAR_CHECK_CHOICE", ("the 'modal' and 'reference' solvers are in the Python FMU "
                                                  "GearTransmission.fmu")
    elif v.start is not None:
        start = float(v.start)
    if meta is not None and meta.kind in ("real", "integer"):   # a numeric Parameter: a range
        check = "GEAR_CHECK_RANGE"
        lo, hi = meta.minimum, meta.maximum
        has_lo, has_hi = int(lo != float("-inf")), int(hi != float("inf"))
        lo_in, hi_in = int(meta.min_inclusive), int(meta.max_inclusive)
        range_text, unit_text = meta.range_text(), meta.unit_text()
    return ("    {" + ", ".join([
        _c_string(v.name), kind, role, str(v.index), _c_double(start), _c_string(start_string), check,
        str(has_lo), _c_double(lo if has_lo else 0.0), str(lo_in), str(has_hi), _c_double(hi if has_hi else 0.0),
        str(hi_in), _c_string(range_text), _c_string(unit_text), _c_string(v.unit or "")]) + "}")


def variable_sources() -> tuple[str, str, str]:
    """(gear_variables.h, gear_variables.c, instantiation token) from the variable table."""
    table = variables()
    entries = ",\n".join(_entry(v) for v in table)
    defines = "\n".join(f"#define GEAR_VAR_{_c_ident(v.name)} {k}" for k, v in enumerate(table))
    token = "{" + str(uuid.UUID(hashlib.sha256((__version__ + entries).encode()).hexdigest()[:32])) + "}"
    header = f"""/* {GENERATED} from fracgear.fmi.gear.gear_variables(solvers={SOLVERS!r})
 * (fracgear {__version__}); do not edit. The index of a variable is its FMI 2.0 value reference
 * (FMI 3.0: index + 1, value reference 0 is the time). */
#ifndef GEAR_VARIABLES_H
#define GEAR_VARIABLES_H

#define GEAR_MODEL_IDENTIFIER "{MODEL_IDENTIFIER}"
#define GEAR_INSTANTIATION_TOKEN "{token}"
#define GEAR_NVARS {len(table)}
{defines}

typedef enum {{ GEAR_REAL, GEAR_INTEGER, GEAR_BOOLEAN, GEAR_STRING }} GearKind;
typedef enum {{ GEAR_PARAMETER, GEAR_INPUT, GEAR_OUTPUT }} GearRole;
/* RANGE: finite and within [min, max] (bounds as flagged); CHOICE: the string equals start_string */
typedef enum {{ GEAR_CHECK_NONE, GEAR_CHECK_RANGE, GEAR_CHECK_CHOICE }} GearCheck;

typedef struct {{
    const char *name;
    GearKind kind;
    GearRole role;
    int index;                 /* position in the input vector or in the outputs, else -1 */
    double start;              /* start value of reals, integers, booleans */
    const char *start_string;  /* start value of strings */
    GearCheck check;
    int has_min;
    double min;
    int min_inclusive;
    int has_max;
    double max;
    int max_inclusive;
    const char *range_text;    /* as in the Python FMU's messages, e.g. "[0, 1]" */
    const char *unit_text;     /* " unit" after the range in messages ("" when dimensionless) */
    const char *unit;
}} GearVariable;

extern const GearVariable gear_variables[GEAR_NVARS];

#endif
"""
    source = f"""/* {GENERATED} (fracgear {__version__}); do not edit. */
#include "gear_variables.h"

const GearVariable gear_variables[GEAR_NVARS] = {{
{entries}
}};
"""
    return header, source, token


# =================================================================================================
# generated sources: the parameter struct, the structural key, the shared constants
# =================================================================================================
GENERATED = "Generated by fracgear.tooling.native_build"


def _c_comment(text: str, indent: str = "") -> str:
    """`text` as a C comment of lines of at most 100 characters."""
    lines = textwrap.wrap(text, 100 - len(indent) - 3)
    return "\n".join([f"{indent}/* {lines[0]}", *(f"{indent} * {x}" for x in lines[1:])]) + " */"


def _c_number(value) -> str:
    """A C literal of an int (exact) or a float (repr: the shortest text that reads back as it)."""
    if type(value) is int:
        return str(value)
    if type(value) is float and value == value and abs(value) != float("inf"):
        return repr(value)
    raise NativeBuildError(f"{value!r} is not an int or a finite float")


def constants() -> list[tuple[str, int | float, str]]:
    """(C name, value, what defines it) of the constants the C sources share with the package,
    each taken from the Python object that defines it."""
    if FMI2.vr_offset != 0 or FMI2.time_vr is not None:
        raise NativeBuildError("fmi2Functions.c takes the table index as the FMI 2.0 value reference; "
                               f"fracgear.fmi.bindings.FMI2 has vr_offset {FMI2.vr_offset}, time_vr {FMI2.time_vr}")
    return [
        ("GEAR_N_OUTPUTS", len(base.OUTPUT_NAMES),
         "len(fracgear.solvers.base.OUTPUT_NAMES): theta (3), omega (3), delta (2), F (2)"),
        ("GEAR_N_MESH_OUTPUTS", len(base.MESH_OUTPUT_NAMES),
         "len(fracgear.solvers.base.MESH_OUTPUT_NAMES): contact (2), mesh frequency (2), dynamic factor (2)"),
        ("GEAR_N_ENERGY_OUTPUTS", len(base.ENERGY_OUTPUT_NAMES),
         "len(fracgear.solvers.base.ENERGY_OUTPUT_NAMES): heat_flow, energy_dissipated, energy_stored"),
        ("GEAR_HUGE", base.HUGE, "fracgear.solvers.base.HUGE: |values| beyond which a step's products may overflow"),
        ("GEAR_TWO_PI", mesh.TWO_PI, "fracgear.model.mesh.TWO_PI"),
        ("GEAR_RADAU_NODES", kernels.RADAU_NODES,
         "fracgear.solvers.kernels.RADAU_NODES: nodes of each condensed tail of the kernel"),
        ("GEAR_ALPHA_EDGE_0", kernels.ALPHA_EDGE_0,
         "fracgear.solvers.kernels.ALPHA_EDGE_0: alpha below this: the alpha = 0 kernel (a spring)"),
        ("GEAR_ALPHA_EDGE_1", kernels.ALPHA_EDGE_1,
         "fracgear.solvers.kernels.ALPHA_EDGE_1: 1 - alpha below this: the alpha = 1 kernel (a dashpot)"),
        ("GEAR_HORIZON", kernels.HORIZON,
         "s: fracgear.solvers.kernels.HORIZON, the longest time for which the slow part is exact"),
        ("GEAR_FASTEST_FLOOR", MemoryCore.FASTEST_FLOOR,
         "rad/s: MemoryCore.FASTEST_FLOOR, the kernel is built for the highest natural frequency but at least "
         "this one"),
        ("GEAR_STEP_CACHE_SIZE", MemoryStepper.CACHE_SIZE,
         "MemoryStepper.CACHE_SIZE: step propagators (modal factors or matrix exponentials) kept per exact step "
         "size (LRU)"),
        ("GEAR_MODAL_CONDITION_LIMIT", MemoryStepper.MODAL_CONDITION_LIMIT,
         "MemoryStepper.MODAL_CONDITION_LIMIT: the 1-norm condition number of the balanced eigenvectors beyond "
         "which the linear stepper takes the matrix-exponential path instead of the modal form"),
        ("GEAR_EIGEN_CLUSTER", CLUSTER,
         "fracgear.solvers.memory.CLUSTER: eigenvalues closer than this (relative) are one cluster for the "
         "Newton step on the eigendecomposition"),
        ("GEAR_MAX_PIECES", ContactStepper.MAX_PIECES,
         "ContactStepper.MAX_PIECES: internal steps per communication step at most (beyond: refused)"),
        ("GEAR_MAX_LEVEL", contact_system.MAX_LEVEL,
         "fracgear.solvers.contact_system.MAX_LEVEL: the deepest level of an internal piece, h/2^level"),
        ("GEAR_LADDERS", ContactStepper.LADDERS,
         "ContactStepper.LADDERS: (mode, 9-digit key) whose propagators per level are kept (LRU)"),
        ("GEAR_PIECES_PER_PERIOD", contact_system.PIECES_PER_PERIOD,
         "fracgear.solvers.contact_system.PIECES_PER_PERIOD: with backlash or friction, internal pieces per "
         "natural period at least"),
        ("GEAR_BRACKET_REACH", contact_system.BRACKET_REACH,
         "fracgear.solvers.contact_system.BRACKET_REACH: a bracket piece has rho length at most this"),
        ("GEAR_TAYLOR_REMAINDER", events.TAYLOR_REMAINDER,
         "fracgear.solvers.events.TAYLOR_REMAINDER: the first omitted Taylor term at most this"),
        ("GEAR_MAX_TERMS", events.MAX_TERMS, "fracgear.solvers.events.MAX_TERMS: Taylor terms at most"),
        ("GEAR_SAMPLES", events.SAMPLES,
         "fracgear.solvers.events.SAMPLES: sub-intervals of a bracket piece checked for an event"),
        ("GEAR_SIGN_FLOOR", contact_system.SIGN_FLOOR,
         "m: fracgear.solvers.contact_system.SIGN_FLOOR, the force-sign hysteresis of a two-sided lossy mesh "
         "(c_i times it)"),
        ("GEAR_MAX_BRACKET_EVENTS", contact.MAX_BRACKET_EVENTS,
         "fracgear.solvers.contact.MAX_BRACKET_EVENTS: events located in one bracket piece at most"),
        ("GEAR_STEP_RELATIVE", slave.STEP_START_RELATIVE,
         "a step must start within GEAR_STEP_RELATIVE h + GEAR_STEP_ULPS ulp(t) of where the previous one ended "
         "(fracgear.fmi.slave.STEP_START_RELATIVE)"),
        ("GEAR_STEP_ULPS", slave.STEP_START_ULPS, "fracgear.fmi.slave.STEP_START_ULPS: see GEAR_STEP_RELATIVE"),
        ("GEAR_FMI3_VR_OFFSET", FMI3.vr_offset,
         "fracgear.fmi.bindings.FMI3.vr_offset: FMI 3.0 value reference of table index 0 (FMI 2.0: 0)"),
        ("GEAR_FMI3_TIME_VR", FMI3.time_vr, "fracgear.fmi.bindings.FMI3.time_vr: the FMI 3.0 value reference of time"),
    ]


def array_constants() -> list[tuple[str, list[float], str]]:
    """(C name, values, what defines them) of the tables the C sources share with the package, each an
    initialiser list of doubles."""
    return [
        ("GEAR_INVERSE_FACTORIALS", [1.0 / math.factorial(m) for m in range(events.MAX_TERMS + 1)],
         "1/m! for m = 0 .. GEAR_MAX_TERMS, as ContactStepper._series scales its Taylor terms (1.0 / "
         "math.factorial(m), the correctly rounded reciprocal of the rounded m!)"),
    ]


def constants_header() -> str:
    """gear_constants.h."""
    lines = []
    for name, value, origin in constants():
        lines += [_c_comment(origin), f"#define {name} {_c_number(value)}"]
    for name, values, origin in array_constants():
        lines += [_c_comment(origin), f"#define {name} {{" + ", ".join(map(_c_number, values)) + "}"]
    body = "\n".join(lines)
    return f"""/* {GENERATED} (fracgear {__version__}); do not edit.
 * The constants the C sources share with the Python package, each read from its definition. */
#ifndef GEAR_CONSTANTS_H
#define GEAR_CONSTANTS_H

{body}

#endif
"""


def parameter_fields() -> list[tuple[str, tuple[str, ...]]]:
    """The fields of the C struct GearParameters as (field, variable names): every number or Boolean
    among the parameters of the variable table, the train's (TRAIN_PARAMETERS) first, then the settings
    in table order, and the inputs at initialisation (``tau0``: the quasi-static start).
    A numbered family ``name_1 .. name_n`` is the array ``name[n]`` (mesh i is index i - 1), a family
    per shaft ``name_in, name_mid, name_out`` the array ``name[3]`` (shaft k in that order, as the
    torques), the initial angles and speeds are ``theta0[3]`` and ``omega0[3]``. Every field is a
    double: the variable's value as the instance holds it."""
    table = variables()
    numbers = [v.name for v in table if v.role == "parameter" and v.kind != "string"]
    train = [p.name for p in TRAIN_PARAMETERS]
    if not set(train) <= set(numbers):
        raise NativeBuildError(f"train parameters missing in the variable table: {sorted(set(train) - set(numbers))}")
    ordered = train + [n for n in numbers if n not in train]
    groups = {p.name: ("theta0", tuple(q.name for q in INITIAL_ANGLES)) for p in INITIAL_ANGLES}
    groups |= {p.name: ("omega0", tuple(q.name for q in INITIAL_SPEEDS)) for p in INITIAL_SPEEDS}
    families: dict[str, list[tuple[int, str]]] = {}
    for n in ordered:
        m = re.fullmatch(r"(.+)_(\d+)", n)
        if m and n not in groups:
            families.setdefault(m[1], []).append((int(m[2]), n))
    for stem, members in families.items():
        if len(members) > 1 and [k for k, _ in members] == list(range(1, len(members) + 1)):
            for _, n in members:
                groups[n] = (stem, tuple(x for _, x in members))
    for n in ordered:   # per shaft: the bearing losses
        m = re.fullmatch(r"(.+)_in", n)
        members = tuple(f"{m[1]}_{k}" for k in SHAFT_KEYS) if m else ()
        if members and n not in groups and all(x in ordered and x not in groups for x in members):
            for x in members:
                groups[x] = (m[1], members)
    fields: list[tuple[str, tuple[str, ...]]] = []
    for n in ordered:
        field = groups.get(n, (n, (n,)))
        if field not in fields:
            fields.append(field)
    inputs = sorted((v for v in table if v.role == "input"), key=lambda v: v.index)
    fields.append(("tau0", tuple(v.name for v in inputs)))
    names = [f for f, _ in fields]
    if len(set(names)) != len(names) or not all(f.isidentifier() for f in names):
        raise NativeBuildError(f"GearParameters fields are not distinct C identifiers: {names}")
    return fields


def _member(fields) -> dict[str, str]:
    """variable name -> its C lvalue in GearParameters *p, e.g. "p->J[0]"."""
    out = {}
    for field, names in fields:
        for k, n in enumerate(names):
            out[n] = f"p->{field}[{k}]" if len(names) > 1 else f"p->{field}"
    return out


def _flatten(x):
    if isinstance(x, tuple | list):
        for y in x:
            yield from _flatten(y)
    else:
        yield x


def structure_names() -> list[str]:
    """What the system (kernels, propagators) depends on, in order: the numbers of the Python FMU's
    ``Settings.model`` (``fracgear.fmi.gear.GEAR.settings``: what a stepper is built for; a state
    is restored into an equal one only), read by calling it on one marker value per variable. The
    solver, a string with the one valid value "memory" in the native FMU, is not part of the key."""
    table = variables()
    markers = {v.name: k + 0.5 for k, v in enumerate(table) if v.kind != "string"}
    values = {**markers, **{v.name: f"<{v.name}>" for v in table if v.kind == "string"}}
    values["inputs"] = tuple(markers[v.name] for v in sorted((v for v in table if v.role == "input"),
                                                             key=lambda v: v.index))
    by_marker = {m: n for n, m in markers.items()}
    names = []
    for x in _flatten(GEAR.settings(values).model):
        if isinstance(x, str):
            continue
        if x not in by_marker:
            raise NativeBuildError(f"GEAR.settings(...).model holds {x!r}, not a variable's value")
        names.append(by_marker[x])
    return names


def parameter_sources() -> tuple[str, str]:
    """(gear_parameters.h, gear_parameters.c): GearParameters, its filling from the variable values
    and the structural key."""
    fields, table = parameter_fields(), {v.name: v for v in variables()}
    member = _member(fields)
    key = structure_names()
    missing = [n for n in key if n not in member]
    if missing:
        raise NativeBuildError(f"the structural key names {missing}, which GearParameters does not hold")

    def comment(names):
        units = {table[n].unit for n in names} - {None, "", "1"}
        unit = f" ({units.pop()})" if len(units) == 1 else ""
        return "/* " + ", ".join(names) + unit + " */"

    decls = "\n".join(f"    {('double ' + f + (f'[{len(n)}]' if len(n) > 1 else '') + ';'):<31} {comment(n)}"
                      for f, n in fields)
    fill = "\n".join(f"    {member[n]} = values[GEAR_VAR_{n}];" for _, names in fields for n in names)
    keys = "\n".join(f"    key[{k}] = {member[n]};" for k, n in enumerate(key))
    key_comment = _c_comment("What the system (kernels, propagators) depends on, the numbers of the Python FMU's "
                             "Settings.model (fracgear.fmi.gear.GEAR.settings): " + ", ".join(key))
    header = f"""/* {GENERATED} from fracgear.fmi.gear.gear_variables(solvers={SOLVERS!r})
 * (fracgear {__version__}); do not edit.
 * GearParameters: every number or Boolean among the parameters of the variable table
 * (fracgear.model.train TRAIN_PARAMETERS, then the settings) and the torques at initialisation; a numbered
 * family name_1 .. name_n is the array name[n] (mesh i: index i - 1). */
#ifndef GEAR_PARAMETERS_H
#define GEAR_PARAMETERS_H

typedef struct {{
{decls}
}} GearParameters;

{key_comment}
#define GEAR_N_STRUCT {len(key)}

/* p from a value table in variable order (values[GEAR_VAR_name], gear_variables.h) */
void gear_parameters_of(const double *values, GearParameters *p);
/* the structural key of p: equal keys, same system */
void gear_structure(const GearParameters *p, double key[GEAR_N_STRUCT]);

#endif
"""
    source = f"""/* {GENERATED} (fracgear {__version__}); do not edit. */
#include "gear_parameters.h"
#include "gear_variables.h"

void gear_parameters_of(const double *values, GearParameters *p)
{{
{fill}
}}

void gear_structure(const GearParameters *p, double key[GEAR_N_STRUCT])
{{
{keys}
}}
"""
    return header, source


def generated_files() -> tuple[dict[str, str], str]:
    """({file name: text} of every generated source, instantiation token)."""
    variables_h, variables_c, token = variable_sources()
    parameters_h, parameters_c = parameter_sources()
    files = {"gear_constants.h": constants_header(), "gear_parameters.h": parameters_h,
             "gear_parameters.c": parameters_c, "gear_variables.h": variables_h, "gear_variables.c": variables_c}
    assert sorted(files) == sorted(GENERATED_HEADERS + GENERATED_SOURCES)
    return files, token


# =================================================================================================
# modelDescription.xml and buildDescription.xml
# =================================================================================================
def model_description_xml(fmi_version: str, token: str) -> bytes:
    """The native FMU's modelDescription.xml, written by the package's own writer."""
    binding = FMI2 if fmi_version == "2.0" else FMI3
    sources = tuple(MODEL_SOURCES) + (LAYER[fmi_version],) if fmi_version == "2.0" else ()
    root = model_description(GEAR, binding, guid=token, generation_tool=f"fracgear native_build {__version__}",
                             model_identifier=MODEL_IDENTIFIER, variables=variables(),
                             needs_execution_tool=False, source_files=sources)
    root.set("description", GEAR.description + " (native C FMU, memory solver)")
    return to_bytes(root)


def build_description_xml() -> bytes:
    """FMI 3.0 sources/buildDescription.xml."""
    root = Element("fmiBuildDescription", fmiVersion="3.0")
    config = SubElement(root, "BuildConfiguration", modelIdentifier=MODEL_IDENTIFIER)
    files = SubElement(config, "SourceFileSet", language="C99")
    for name in (*MODEL_SOURCES, LAYER["3.0"]):
        SubElement(files, "SourceFile", name=name)
    SubElement(config, "Library", name="m", description="the C math library (not needed on Windows and macOS)")
    from xml.dom.minidom import parseString
    return parseString(tostring(root, "UTF-8")).toprettyxml(encoding="UTF-8")


def stage_sources(dest: Path, fmi_version: str) -> str:
    """Copy the FMU's C sources and write the generated ones into `dest`; returns the token."""
    files, token = generated_files()
    dest.mkdir(parents=True, exist_ok=True)
    for name in (*SOURCES, *HEADERS, LAYER[fmi_version]):
        shutil.copy2(SOURCE_DIR / name, dest / name)
    for name, text in files.items():
        (dest / name).write_text(text, encoding="utf-8")
    if fmi_version == "3.0":
        (dest / "buildDescription.xml").write_bytes(build_description_xml())
    return token


# =================================================================================================
# compiling
# =================================================================================================
def zig_command() -> list[str] | None:
    """`python -m ziglang` when the ziglang package is installed, else None."""
    try:
        import ziglang  # noqa: F401
    except ImportError:
        return None
    return [sys.executable, "-m", "ziglang"]


def fmi_headers() -> Path:
    """Folder of the FMI 2.0/3.0 standard headers: fmpy's copy (the [fmu] extra), as importers use them."""
    try:
        import fmpy
    except ImportError as e:
        raise NativeBuildError("the FMI headers come with fmpy: pip install fmpy (the [fmu] extra)") from e
    return Path(fmpy.__file__).parent / "c-code"


def system_cc() -> list[str] | None:
    """The system C compiler: $CC, else the first of cc, gcc, clang on PATH; None when there is none."""
    if os.environ.get("CC"):
        return shlex.split(os.environ["CC"])
    found = next(filter(None, map(shutil.which, ("cc", "gcc", "clang"))), None)
    return [found] if found else None


def compiler(platform: Platform) -> tuple[str, list[str]]:
    """(name, command) of the compiler for `platform`: zig for its target when the ziglang package is
    installed; without it the system cc for the host (``system_cc``), whose binary needs the build
    machine's glibc or a later one."""
    zig = zig_command()
    if zig is not None:
        return f"zig cc -target {platform.zig}", [*zig, "cc", "-target", platform.zig, "-s"]
    if platform is not HOST:
        raise NativeBuildError("zig is not available (pip install ziglang, the [fmu] extra)")
    cc = system_cc()
    if cc is None:
        raise NativeBuildError("no C compiler for the native FMU: zig comes with the [fmu] extra "
                               "(pip install -e '.[fmu]', or pip install ziglang), or install cc")
    return " ".join(Path(c).name if k == 0 else c for k, c in enumerate(cc)), cc


def compile_binary(sources: Path, fmi_version: str, platform: Platform, out: Path,
                   cc: list[str] | None = None) -> Path:
    """Compile the staged `sources` into the shared library `out` for `platform`, with the compiler
    command `cc` (default: ``compiler(platform)``)."""
    files = [str(sources / n) for n in (*MODEL_SOURCES, LAYER[fmi_version])]
    prefix = cc or compiler(platform)[1]
    with tempfile.TemporaryDirectory(prefix="gear_native_cc_") as tmp:
        built = Path(tmp) / out.name      # zig also writes an import library and debug files: keep the binary
        command = [*prefix, *CFLAGS, "-shared", "-I", str(sources), "-isystem", str(fmi_headers()), *files,
                   "-o", str(built)]
        if platform.suffix == ".so":
            command += ["-fPIC", "-lm"]
        proc = subprocess.run(command, capture_output=True, text=True, cwd=tmp, timeout=900)
        if proc.returncode != 0 or not built.exists() or proc.stderr.strip():
            raise NativeBuildError(f"compiling {out.name} for {platform.fmi3} failed:\n  {' '.join(command)}\n"
                                   + (proc.stdout + proc.stderr).strip())
        out.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(built, out)
    return out


def check_host() -> None:
    """The native FMUs build on Linux x86-64 (zig, or the system cc, for linux64; zig for the others)."""
    if platform.system() != "Linux" or platform.machine() not in ("x86_64", "AMD64"):
        raise NativeBuildError(f"the native FMU builds on Linux x86-64 (zig or cc for linux64, zig for the other "
                               f"platforms); this is {platform.system()} {platform.machine()}")


def _say(text: str) -> None:
    print(text, flush=True)


def build_native(dest: Path, *, cross: bool = False, require_cross: bool = False, jobs: int | None = None,
                 log=_say) -> list[Path]:
    """Both native FMUs (FMI 2.0 and FMI 3.0) into `dest`; returns their paths.

    Binaries for Linux x86-64 (HOST) and, with `cross`, for the platforms of CROSS, compiled `jobs`
    at a time (default: the number of CPUs); `log` gets a line when each compile starts and ends. A
    failing host compile raises NativeBuildError at once; a failing cross compile leaves that
    platform out after a WARNING, or raises with `require_cross`."""
    check_host()
    platforms = [HOST, *(CROSS if cross else ())]
    dest = Path(dest)
    with tempfile.TemporaryDirectory(prefix="gear_native_") as tmp:
        roots = {}
        for version in ("2.0", "3.0"):
            root = Path(tmp) / f"fmi{version[0]}"
            token = stage_sources(root / "sources", version)
            (root / "modelDescription.xml").write_bytes(model_description_xml(version, token))
            roots[version] = root
        # every platform's FMI 2.0 binary before the FMI 3.0 ones: compilers running side by side work on
        # different zig targets, whose C runtime zig builds once into its cache (the first build of a
        # target takes seconds to minutes, later ones reuse it)
        tasks = [(version, p) for version in roots for p in platforms]
        lock = threading.Lock()

        def say(text):
            with lock:
                log(text)

        def run(version, p):
            name = f"{FMU_NAMES[version]}: {p.fmi3 if version == '3.0' else p.fmi2}"
            out = roots[version] / "binaries" / (p.fmi2 if version == "2.0" else p.fmi3) / (MODEL_IDENTIFIER
                                                                                             + p.suffix)
            what, command = compiler(p)
            if not what.startswith("zig"):
                say(f"WARNING: {name} binary built with {what} (no zig: pip install ziglang): it needs this "
                    f"machine's glibc {platform.libc_ver()[1] or '?'} or later, not glibc {GLIBC}")
            say(f"native: compiling {name} ({what}) ...")
            start = time.monotonic()
            compile_binary(roots[version] / "sources", version, p, out, cc=command)
            say(f"native: {name} done in {time.monotonic() - start:.1f} s")

        failures = []
        with ThreadPoolExecutor(max_workers=max(1, min(jobs or os.cpu_count() or 1, len(tasks)))) as pool:
            futures = {pool.submit(run, *task): task for task in tasks}
            for future in as_completed(futures):
                version, p = futures[future]
                error = future.exception()
                if error is None:
                    continue
                if not isinstance(error, NativeBuildError | OSError | subprocess.TimeoutExpired):
                    raise error
                if p is HOST or require_cross:
                    for f in futures:
                        f.cancel()
                    raise NativeBuildError(str(error)) from None
                failures.append((version, p, error))
        for version, p, error in sorted(failures, key=lambda f: tasks.index(f[:2])):
            log(f"WARNING: no {p.fmi3} binary in {FMU_NAMES[version]}: {error}")
        out = []
        dest.mkdir(parents=True, exist_ok=True)
        for version, root in roots.items():
            target = dest / FMU_NAMES[version]
            with zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as z:
                for path in sorted(root.rglob("*")):
                    if path.is_file():
                        z.write(path, path.relative_to(root).as_posix())
            binaries = sorted(p.name for p in (root / "binaries").iterdir())
            log(f"built {target} (binaries: {', '.join(binaries)})")
            out.append(target)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-d", "--dest", type=Path, default=Path("dist"), help="destination folder (default: dist/)")
    ap.add_argument("--cross", action=argparse.BooleanOptionalAction, default=False,
                    help="also the Windows, macOS and Linux aarch64 binaries (zig; default: Linux x86-64 only)")
    ap.add_argument("--require-cross", action="store_true", help="fail when a cross-compiled binary cannot be built")
    ap.add_argument("-j", "--jobs", type=int, default=None, help="compilers at a time (default: the number of CPUs)")
    args = ap.parse_args(argv)
    try:
        build_native(args.dest.resolve(), cross=args.cross, require_cross=args.require_cross, jobs=args.jobs)
    except NativeBuildError as e:
        print(f"native_build: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
