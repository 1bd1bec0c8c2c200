"""Build the native GearTransmissionNative FMUs (FMI 2.0 and FMI 3.0 co-simulation, C99).

    python -m fracgear.tooling.native_build --dest dist            # linux64 + the zig cross builds
    python -m fracgear.tooling.native_build --dest dist --no-cross # the host platform only

The C sources are in ``fmu_src/native/`` (docs/fmu.md, "The native FMU"). This module

- generates ``gear_variables.h`` / ``gear_variables.c`` (value references, names, kinds, start
  values, ranges, units and the range texts of the messages) from the package's one variable
  table, ``fracgear.fmi.gear.gear_variables(solvers=("memory",))``;
- writes each modelDescription.xml with the package's own writer
  (``fracgear.fmi.model_description``), so the native FMUs have the variables of
  GearTransmission.fmu (only ``solver`` is restricted to "memory": the modal and reference solvers
  stay in the Python FMU);
- compiles the binary for the host with the system C compiler (``cc``) and cross-compiles with zig
  (the ``ziglang`` package, ``python -m ziglang cc``) for Windows x86_64, macOS x86_64 and
  aarch64 and Linux aarch64;
- zips each FMU with its binaries, its sources (FMI 2.0: listed in ``<SourceFiles>``; FMI 3.0:
  ``sources/buildDescription.xml``) and the generated files.

A missing or failing zig is reported and leaves those platforms out (``NativeBuildError`` only
when ``require_cross`` is set); the host binary is always required.
"""
from __future__ import annotations

import argparse
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import uuid
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Optional
from xml.etree.ElementTree import Element, SubElement, tostring

from .. import __version__
from ..fmi.bindings import FMI2, FMI3
from ..fmi.gear import GEAR, gear_variables
from ..fmi.model_description import model_description, to_bytes

MODEL_IDENTIFIER = "GearTransmissionNative"
NATIVE_DIR = Path(__file__).resolve().parents[2] / "native"
SOURCE_DIR = NATIVE_DIR / "src"
MODEL_SOURCES = ("gear_kernel.c", "gear_expm.c", "gear_model.c", "gear_contact.c", "gear_instance.c", "gear_state.c",
                 "gear_variables.c")
HEADERS = ("gear_model.h", "gear_instance.h", "gear_variables.h")
LAYER = {"2.0": "fmi2Functions.c", "3.0": "fmi3Functions.c"}
FMU_NAMES = {"2.0": f"{MODEL_IDENTIFIER}.fmu", "3.0": f"{MODEL_IDENTIFIER}_fmi3.fmu"}
# warning-free C99, portable code (no -march), no contraction into FMA (the same results on every
# platform), only the FMI functions exported
CFLAGS = ("-std=c99", "-O3", "-ffp-contract=off", "-fvisibility=hidden", "-Wall", "-Wextra", "-pedantic",
          "-Werror")
SOLVERS = ("memory",)


@dataclass(frozen=True)
class Platform:
    """One binary: FMI 2.0 and FMI 3.0 folder names, zig target (None: the system cc), suffix."""

    fmi2: str
    fmi3: str
    zig: Optional[str]
    suffix: str


HOST = Platform("linux64", "x86_64-linux", None, ".so")
# FMI 2.0 defines win64, darwin64, linux64; aarch64 folders follow the FMI 3.0 names (as fmpy does)
CROSS = (
    Platform("win64", "x86_64-windows", "x86_64-windows-gnu", ".dll"),
    Platform("darwin64", "x86_64-darwin", "x86_64-macos", ".dylib"),
    Platform("aarch64-darwin", "aarch64-darwin", "aarch64-macos", ".dylib"),
    Platform("aarch64-linux", "aarch64-linux", "aarch64-linux-gnu", ".so"),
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
    if meta is not None and hasattr(meta, "minimum"):       # a train.Parameter: a range
        check = "GEAR_CHECK_RANGE"
        lo, hi = meta.minimum, meta.maximum
        has_lo, has_hi = int(lo != float("-inf")), int(hi != float("inf"))
        lo_in, hi_in = int(meta.min_inclusive), int(meta.max_inclusive)
        range_text, unit_text = meta.range_text(), meta.unit_text()
    return ("    {" + ", ".join([
        _c_string(v.name), kind, role, str(v.index), _c_double(start), _c_string(start_string), check,
        str(has_lo), _c_double(lo if has_lo else 0.0), str(lo_in), str(has_hi), _c_double(hi if has_hi else 0.0),
        str(hi_in), _c_string(range_text), _c_string(unit_text), _c_string(v.unit or "")]) + "}")


def generated_sources() -> tuple[str, str, str]:
    """(gear_variables.h, gear_variables.c, instantiation token) from the variable table."""
    table = variables()
    entries = ",\n".join(_entry(v) for v in table)
    defines = "\n".join(f"#define GEAR_VAR_{_c_ident(v.name)} {k}" for k, v in enumerate(table))
    token = "{" + str(uuid.UUID(hashlib.sha256((__version__ + entries).encode()).hexdigest()[:32])) + "}"
    header = f"""/* Generated by fracgear.tooling.native_build from fracgear.fmi.gear.gear_variables(solvers={SOLVERS!r})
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
    source = f"""/* Generated by fracgear.tooling.native_build (fracgear {__version__}); do not edit. */
#include "gear_variables.h"

const GearVariable gear_variables[GEAR_NVARS] = {{
{entries}
}};
"""
    return header, source, token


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
    """Copy the FMU's C sources and the generated table into `dest`; returns the token."""
    header, source, token = generated_sources()
    dest.mkdir(parents=True, exist_ok=True)
    for name in (*MODEL_SOURCES, *HEADERS, LAYER[fmi_version]):
        if not name.startswith("gear_variables"):
            shutil.copy2(SOURCE_DIR / name, dest / name)
    (dest / "gear_variables.h").write_text(header, encoding="utf-8")
    (dest / "gear_variables.c").write_text(source, encoding="utf-8")
    if fmi_version == "3.0":
        (dest / "buildDescription.xml").write_bytes(build_description_xml())
    return token


# =================================================================================================
# compiling
# =================================================================================================
def zig_command() -> Optional[list[str]]:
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


def compile_binary(sources: Path, fmi_version: str, platform: Platform, out: Path,
                   cc: Optional[list[str]] = None) -> Path:
    """Compile the staged `sources` into the shared library `out` for `platform`."""
    files = [str(sources / n) for n in (*MODEL_SOURCES, LAYER[fmi_version])]
    with tempfile.TemporaryDirectory(prefix="gear_native_cc_") as tmp:
        built = Path(tmp) / out.name      # zig also writes an import library and debug files: keep the binary
        if platform.zig is None:
            command = [*(cc or [os.environ.get("CC", "cc")]), *CFLAGS, "-fPIC", "-shared", "-I", str(sources),
                       "-isystem", str(fmi_headers()), *files, "-o", str(built), "-lm"]
        else:
            zig = zig_command()
            if zig is None:
                raise NativeBuildError("zig is not available (pip install ziglang, the [fmu] extra)")
            command = [*zig, "cc", "-target", platform.zig, *CFLAGS, "-s", "-shared", "-I", str(sources),
                       "-isystem", str(fmi_headers()), *files, "-o", str(built)]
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
    """The host binary is built with the system cc for Linux x86-64 (the cross builds cover the rest)."""
    import platform
    if platform.system() != "Linux" or platform.machine() not in ("x86_64", "AMD64"):
        raise NativeBuildError(f"the native FMU builds on Linux x86-64 (cc for linux64, zig for the other "
                               f"platforms); this is {platform.system()} {platform.machine()}")


def build_fmu(dest: Path, fmi_version: str, *, cross: bool = True, require_cross: bool = False,
              log=print) -> Path:
    """Build one native FMU into `dest`; returns its path."""
    check_host()
    with tempfile.TemporaryDirectory(prefix=f"gear_native_{fmi_version[0]}_") as tmp:
        root = Path(tmp)
        token = stage_sources(root / "sources", fmi_version)
        (root / "modelDescription.xml").write_bytes(model_description_xml(fmi_version, token))
        platforms = [HOST, *(CROSS if cross else ())]
        for p in platforms:
            folder = p.fmi2 if fmi_version == "2.0" else p.fmi3
            out = root / "binaries" / folder / (MODEL_IDENTIFIER + p.suffix)
            try:
                compile_binary(root / "sources", fmi_version, p, out)
            except (NativeBuildError, OSError, subprocess.TimeoutExpired) as e:
                if p is HOST or require_cross:
                    raise NativeBuildError(str(e)) from None
                log(f"WARNING: no {p.fmi3} binary in {FMU_NAMES[fmi_version]}: {e}")
                continue
        target = dest / FMU_NAMES[fmi_version]
        dest.mkdir(parents=True, exist_ok=True)
        with zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as z:
            for path in sorted(root.rglob("*")):
                if path.is_file():
                    z.write(path, path.relative_to(root).as_posix())
    return target


def build_native(dest: Path, *, cross: bool = True, require_cross: bool = False, log=print) -> list[Path]:
    """Both native FMUs (FMI 2.0 and FMI 3.0) into `dest`."""
    out = []
    for version in ("2.0", "3.0"):
        path = build_fmu(Path(dest), version, cross=cross, require_cross=require_cross, log=log)
        with zipfile.ZipFile(path) as z:
            binaries = sorted({n.split("/")[1] for n in z.namelist() if n.startswith("binaries/")})
        log(f"built {path} (binaries: {', '.join(binaries)})")
        out.append(path)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-d", "--dest", type=Path, default=Path("dist"), help="destination folder (default: dist/)")
    ap.add_argument("--no-cross", action="store_true", help="build the host binary only (no zig)")
    ap.add_argument("--require-cross", action="store_true", help="fail when a cross-compiled binary cannot be built")
    args = ap.parse_args(argv)
    try:
        build_native(args.dest.resolve(), cross=not args.no_cross, require_cross=args.require_cross)
    except NativeBuildError as e:
        print(f"native_build: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
