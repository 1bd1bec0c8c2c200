#!/usr/bin/env python3
"""Build, then check, the GearTransmission co-simulation FMUs, the companion machine FMUs and the
drive-gear-load system files.

    python build_fmu.py                      # everything into dist/ (see below)
    python build_fmu.py --dest out --only fmi2
    python build_fmu.py --only drive load    # several targets
    python build_fmu.py --no-validate        # build only
    python build_fmu.py --no-smoke           # build and validate, no smoke runs

Targets (``--only``, default all): ``fmi2`` GearTransmission.fmu (FMI 2.0), ``fmi3``
GearTransmission_fmi3.fmu (FMI 3.0), ``drive`` DriveMotor.fmu and ``load`` LoadMachine.fmu (FMI
2.0), ``system`` DriveGearLoad.ssp (SSP 1.0: the three FMI 2.0 FMUs and SystemStructure.ssd) and
OspSystemStructure.xml (libcosim; it references the FMUs next to it). ``system`` builds the FMUs
it needs when they are not in the destination yet. ``native`` GearTransmissionNative.fmu and
GearTransmissionNative_fmi3.fmu (C, no Python at run time; ``fracgear.tooling.native_build``: Linux
x86-64 with zig, linked for glibc 2.17; ``--cross`` adds Windows x86-64, macOS x86-64/arm64 and Linux
aarch64, compiled in parallel, ``-j N`` compilers at a time).

Each Python FMU bundles its slave script, the runtime part of the ``fracgear`` package (``RUNTIME``)
under a private name of its own (``bundled_package``: it never replaces or shadows an installed
fracgear) and ``requirements.txt`` (the package's runtime dependencies, for ``pip install -r`` or
``pythonfmu deploy``) in its ``resources/`` folder. The FMI 2.0 FMUs carry, for Linux x86-64,
pythonfmu 0.7.0's export library built from its sources with the patch of fmu_src/pythonfmu_export,
the FMI 3.0 FMU pythonfmu3 0.3.4's with the patch of fmu_src/pythonfmu3_export (Error where the FMI
standard asks for it; cmake and a C++ compiler, cached in build/); for Windows they keep pythonfmu's
and pythonfmu3's own binaries. The steps:

1. build every target;
2. validate: ``fmpy validate`` (no problems), ``fmutool -input X.fmu -check`` from
   fmu-manipulation-toolbox (compliant), and the SSP against the SSP 1.0 schema and the system
   definition;
3. smoke runs: ``tools/smoke_run.py`` simulates each FMU for a few steps in a fresh Python
   process, and the system under fmpy.ssp and libcosim (SSP and OSP file), which must agree.

Every check prints one line, ``ok`` or ``FAIL`` with the reason; any failure exits with status 1.
"""
from __future__ import annotations

import argparse
import ast
import hashlib
import importlib
import importlib.metadata
import os
import platform
import re
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import zipfile
from pathlib import Path
from typing import NamedTuple

from fracgear import __version__
from fracgear.tooling import system

HERE = Path(__file__).resolve().parent
SRC = HERE / "fmu_src"
PACKAGE = SRC / "fracgear"
SMOKE = HERE / "tools" / "smoke_run.py"
# the runtime part of the package, the only one an FMU carries: the tooling (CLI, figures, sweeps,
# native build, fmpy driver) and the library driver `simulation` run around FMUs, never inside one
RUNTIME = ("__init__.py", "parameters.py", "model", "solvers", "fmi")
CACHES = ("__pycache__", "*.pyc")
EXPORT_CACHE = HERE / "build" / "pythonfmu-export"


class Export(NamedTuple):
    """The export library (the FMU's binary) of one pythonfmu package: its upstream sources and our patch in
    `folder` (upstream/, the patch, README.md), built by export_binary() for Linux x86-64."""

    package: str        # the Python package whose FMUs carry it
    version: str        # the version the sources are from (the installed package must be this one)
    fmi: str
    folder: Path
    patch: str
    platform: str       # the FMU's binaries/ folder the built library replaces

    @property
    def label(self) -> str:
        return f"{self.fmi} binary"


EXPORTS = {
    "pythonfmu": Export("pythonfmu", "0.7.0", "FMI 2.0", SRC / "pythonfmu_export", "fmi2-status.patch", "linux64"),
    "pythonfmu3": Export("pythonfmu3", "0.3.4", "FMI 3.0", SRC / "pythonfmu3_export", "fmi3-status.patch",
                         "x86_64-linux"),
}
SLAVES = {       # target -> (slave script, FMU file, pythonfmu package)
    "fmi2": (SRC / "GearTransmission.py", "GearTransmission.fmu", "pythonfmu"),
    "fmi3": (SRC / "GearTransmission_fmi3.py", "GearTransmission_fmi3.fmu", "pythonfmu3"),
    "drive": (SRC / "DriveMotor.py", "DriveMotor.fmu", "pythonfmu"),
    "load": (SRC / "LoadMachine.py", "LoadMachine.fmu", "pythonfmu"),
}
SYSTEM = "system"                       # target: DriveGearLoad.ssp + OspSystemStructure.xml
SYSTEM_NEEDS = ("fmi2", "drive", "load")
NATIVE = "native"                       # target: the C FMUs (fracgear.tooling.native_build)
TARGETS = (*SLAVES, SYSTEM, NATIVE)


class BuildError(RuntimeError):
    pass


# =================================================================================================
# 1. build
# =================================================================================================
def runtime_requirements() -> list[str]:
    """The package's runtime dependencies from pyproject.toml ([project] dependencies)."""
    text = (HERE / "pyproject.toml").read_text(encoding="utf-8")
    try:
        import tomllib
        return list(tomllib.loads(text)["project"]["dependencies"])
    except ModuleNotFoundError:  # Python 3.10: minimal parse of the dependencies array
        m = re.search(r"^dependencies\s*=\s*\[(.*?)\]", text, re.S | re.M)
        return re.findall(r'"([^"]+)"', m.group(1)) if m else []


def bundled_package(model: str) -> str:
    """The name of the package inside the FMU `model`: private, and the FMU's own.

    Not ``fracgear``, so that an FMU running in a process with fracgear installed neither replaces
    nor shadows it (the package's imports are relative); one per FMU, because a process may run
    several FMUs one after the other, each from a folder the importer deletes when it is done with
    it, and a package shared by name would look for its modules in the first, deleted one."""
    return f"_fracgear_fmu_{__version__.replace('.', '_')}_{model}"


FRACGEAR_IMPORT = re.compile(r"^(\s*from\s+)fracgear(?=[.\s])", re.M)


def bundled_script(script: Path, package: str) -> str:
    """The slave script as the FMU carries it: its imports of fracgear name the bundled `package`."""
    text, count = FRACGEAR_IMPORT.subn(rf"\g<1>{package}", script.read_text(encoding="utf-8"))
    left = [node.lineno for node in ast.walk(ast.parse(text))
            if isinstance(node, ast.Import) and any(a.name.split(".")[0] == "fracgear" for a in node.names)
            or isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] == "fracgear"]
    if not count or left:
        raise BuildError(f"{script.name}: the slave script must import fracgear as `from fracgear.… import …` "
                         f"(lines {left} are not rewritten to the bundled package)")
    return text


def stage_resources(staging: Path, package: str) -> list[Path]:
    """Copy the runtime part of the fracgear package (without caches) as `package` and write
    requirements.txt into `staging`."""
    pkg = staging / package
    pkg.mkdir()
    for name in RUNTIME:
        if (PACKAGE / name).is_dir():
            shutil.copytree(PACKAGE / name, pkg / name, ignore=shutil.ignore_patterns(*CACHES))
        else:
            shutil.copy2(PACKAGE / name, pkg / name)
    req = staging / "requirements.txt"
    req.write_text("# runtime dependencies of the bundled fracgear package (pythonfmu deploy -f X.fmu)\n"
                   + "\n".join(runtime_requirements()) + "\n", encoding="utf-8")
    return [pkg, req]


def build_fmus(dest: Path, kinds) -> list[Path]:
    """Build the FMUs named in `kinds` (keys of SLAVES) into dest with pythonfmu / pythonfmu3, each with
    the binary of export_binary() for its package where it can be built."""
    out = []
    dest.mkdir(parents=True, exist_ok=True)
    binaries = {package: export_binary(EXPORTS[package]) for package in dict.fromkeys(SLAVES[k][2] for k in kinds)}
    for kind in kinds:
        script, fmu_name, package = SLAVES[kind]
        builder = importlib.import_module(f"{package}.builder").FmuBuilder
        with tempfile.TemporaryDirectory(prefix=f"gear_{kind}_") as tmp:
            staging = Path(tmp) / "resources"       # the script next to its package, as in the FMU
            staging.mkdir()
            private = bundled_package(script.stem)
            files = stage_resources(staging, private)
            (staging / script.name).write_text(bundled_script(script, private), encoding="utf-8")
            built = Path(builder.build_FMU(staging / script.name, dest=Path(tmp) / "out", project_files=files))
            if binaries[package] is not None:
                replace_member(built, f"binaries/{EXPORTS[package].platform}/{script.stem}.so",
                               binaries[package].read_bytes())
            target = dest / fmu_name
            shutil.move(str(built), str(target))
        print(f"built {target}")
        out.append(target)
    return out


def replace_member(archive: Path, name: str, data: bytes) -> None:
    """Replace the member `name` of the zip `archive` by `data` (BuildError if it has none)."""
    new = archive.with_name(archive.name + ".new")
    with zipfile.ZipFile(archive) as zin, zipfile.ZipFile(new, "w") as zout:
        if name not in zin.namelist():
            raise BuildError(f"{archive.name} has no {name}")
        for item in zin.infolist():
            zout.writestr(item, data if item.filename == name else zin.read(item.filename))
    os.replace(new, archive)


# --- the binaries: pythonfmu's and pythonfmu3's export libraries with our patches --------------------
def _first_line(cmd: list[str]) -> str:
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    return (out.stdout or out.stderr).strip().splitlines()[0] if out.returncode == 0 else ""


def _export_tools() -> tuple[str, str] | str:
    """(cmake, C++ compiler) for the export library, or why there are none."""
    cmake = shutil.which("cmake", path=f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}")
    cxx = os.environ.get("CXX") or next(filter(None, map(shutil.which, ("c++", "g++", "clang++"))), None)
    if not cmake:
        return "no cmake (it comes with the fmu extra: pip install -e '.[fmu]')"
    if not cxx:
        return "no C++ compiler (c++, g++ or clang++ on PATH, or CXX)"
    return cmake, cxx


def export_binary(export: Export) -> Path | None:
    """The export library of `export` (pythonfmu 0.7.0's for FMI 2.0, pythonfmu3 0.3.4's for FMI 3.0) for
    Linux x86-64, built from its folder: the upstream sources with its patch applied (the FMU reports
    Error where the FMI standard asks for it; README.md there), compiled with cmake against this
    Python's headers (stable ABI).

    Built once per sources, patch, tools and Python and cached in build/pythonfmu-export/ (about
    15 s). None, after a WARNING, where it cannot be built (another platform, no cmake, no C++
    compiler, another installed version of the package than the sources'): the FMUs then keep the
    package's own binary; a failing build is a BuildError."""
    own = f"the {export.fmi} FMUs keep {export.package}'s own binary"
    if not (sys.platform.startswith("linux") and platform.machine().lower() in ("x86_64", "amd64")):
        print(f"WARNING: {own}: the patched one is built on Linux x86-64 only "
              f"(this is {sys.platform} {platform.machine()})", flush=True)
        return None
    try:
        installed = importlib.metadata.version(export.package)
    except importlib.metadata.PackageNotFoundError:
        installed = "none"
    if installed != export.version:
        print(f"WARNING: {own} (which does not meet the error contract, docs/fmu.md): the patched one is built from "
              f"{export.package} {export.version}'s sources, {installed} is installed", flush=True)
        return None
    tools = _export_tools()
    if isinstance(tools, str):
        print(f"WARNING: {own} (which does not meet the error contract, docs/fmu.md): {tools}", flush=True)
        return None
    cmake, cxx = tools
    include = sysconfig.get_paths()["include"]
    patch_file = export.folder / export.patch
    key = hashlib.sha256(export.package.encode() + b"\0")
    for f in [*sorted(p for p in (export.folder / "upstream").rglob("*") if p.is_file()), patch_file]:
        key.update(str(f.relative_to(export.folder)).encode() + b"\0" + f.read_bytes())
    for part in (_first_line([cmake, "--version"]), cxx, _first_line([cxx, "--version"]), include,
                 sysconfig.get_config_var("VERSION") or ""):
        key.update(part.encode() + b"\0")
    cached = EXPORT_CACHE / f"{export.package}-{key.hexdigest()[:16]}" / "libpythonfmu-export.so"
    if cached.exists():
        print(f"{export.label}: {cached.relative_to(HERE)} (cached)", flush=True)
        return cached
    print(f"{export.label}: building {export.package} {export.version}'s export library with {export.patch} "
          f"({Path(cmake).name}, {Path(cxx).name}; about 15 s) ...", flush=True)
    with tempfile.TemporaryDirectory(prefix=f"{export.package}_export_") as tmp:
        src = Path(tmp) / "pythonfmu-export"   # upstream writes the library to ../resources/binaries/<platform>
        shutil.copytree(export.folder / "upstream", src)
        patch = (["patch", "-p1", "--forward", "--batch", "-i", str(patch_file)] if shutil.which("patch")
                 else ["git", "apply", str(patch_file)])
        steps = [patch,
                 [cmake, "-S", str(src), "-B", str(src / "build"), "-DCMAKE_BUILD_TYPE=Release",
                  f"-DCMAKE_CXX_COMPILER={cxx}", f"-DPython3_EXECUTABLE={sys.executable}",
                  f"-DPython3_INCLUDE_DIR={include}"],
                 [cmake, "--build", str(src / "build"), "--config", "Release", "--parallel", "2"]]
        for cmd in steps:
            try:
                proc = subprocess.run(cmd, cwd=src, capture_output=True, text=True, timeout=900)
            except OSError as e:
                raise BuildError(f"{export.label}: {cmd[0]}: {e}") from None
            if proc.returncode != 0:
                raise BuildError(f"{export.label}: `{' '.join(cmd)}` failed ({proc.returncode}):\n"
                                 f"{(proc.stdout + proc.stderr)[-4000:]}")
        built = next((Path(tmp) / "resources" / "binaries").glob("*/libpythonfmu-export.so"))
        cached.parent.mkdir(parents=True, exist_ok=True)
        partial = cached.with_name(f".{os.getpid()}.so")     # concurrent builds: each renames a whole file
        shutil.copy2(built, partial)
        os.replace(partial, cached)
    print(f"{export.label}: built {cached.relative_to(HERE)}", flush=True)
    return cached


def build_system(dest: Path) -> list[Path]:
    """dest/DriveGearLoad.ssp (with the FMI 2.0 FMUs from dest) and dest/OspSystemStructure.xml."""
    files = [system.write_ssp(dest / system.SSP_FILE, dest), system.write_osp(dest / system.OSP_FILE)]
    for p in files:
        print(f"built {p}")
    return files


# =================================================================================================
# 2. validate
# =================================================================================================
def _tool(name: str) -> str:
    exe = Path(sys.executable).parent / name
    if exe.exists():
        return str(exe)
    found = shutil.which(name)
    if not found:
        raise BuildError(f"{name} not found (install the test extras: pip install -e '.[test]')")
    return found


def validate_fmpy(fmu: Path) -> list[str]:
    """Problems `fmpy validate` finds (empty: none)."""
    from fmpy.validation import validate_fmu
    return list(validate_fmu(str(fmu)))


def validate_fmutool(fmu: Path) -> tuple[bool, str]:
    """Run `fmutool -input X -check`; compliant when it reports no error."""
    proc = subprocess.run([_tool("fmutool"), "-input", str(fmu), "-check"],
                          capture_output=True, text=True, timeout=300)
    text = (proc.stdout + proc.stderr).strip()
    errors = [line for line in text.splitlines() if line.lstrip().startswith(("ERROR", "CRITICAL"))]
    good = (proc.returncode == 0 and not errors and "seems to be compliant with FMI-" in text
            and "No semantic error" in text)
    return good, text


def validate_ssd(ssp: Path) -> list[str]:
    """Problems of the SSP: SSP 1.0 schema (fmpy's copy), components, connections, FMUs present."""
    import zipfile

    from fmpy.ssp.ssd import read_ssd
    try:
        ssd = read_ssd(str(ssp), validate=True)
    except Exception as e:   # report any parser/schema error
        return [f"SystemStructure.ssd: {type(e).__name__}: {e}"]
    problems = []
    names = [c.name for c in ssd.system.elements]
    if names != list(system.COMPONENTS):
        problems.append(f"components {names} != {list(system.COMPONENTS)}")
    with zipfile.ZipFile(ssp) as z:
        members = set(z.namelist())
    problems += [f"resources/{fmu} missing from the archive" for fmu in system.COMPONENTS.values()
                 if f"resources/{fmu}" not in members]
    got = {(c.startElement, c.startConnector, c.endElement, c.endConnector) for c in ssd.system.connections}
    if got != set(system.CONNECTIONS):
        problems.append(f"connections {sorted(got)} != {sorted(system.CONNECTIONS)}")
    return problems


def _report(check: str, name: str, problems: list[str], summary: str = "") -> bool:
    """One line per check: ok (with an optional summary) or FAIL and the problems, indented."""
    if not problems:
        print(f"ok   {check} {name}" + (f": {summary}" if summary else ""))
        return True
    print(f"FAIL {check} {name}:")
    for p in problems:
        print("    " + p.replace("\n", "\n    "))
    return False


def validate(fmus, smoke: bool = True) -> bool:
    """fmpy validate and fmutool -check of each FMU, then (smoke) its smoke run."""
    ok = True
    for fmu in fmus:
        ok &= _report("fmpy validate", fmu.name, validate_fmpy(fmu), "No problems found")
        good, text = validate_fmutool(fmu)
        summary = "; ".join(line.split("|", 1)[-1].strip() for line in text.splitlines()
                            if "compliant" in line or "semantic error" in line)
        ok &= _report("fmutool -check", fmu.name, [] if good else [text], summary)
    if smoke:
        ok &= all([smoke_run(fmu) for fmu in fmus])
    return ok


def validate_system(ssp: Path, osp: Path, smoke: bool = True) -> bool:
    ok = _report("SSP 1.0 schema and structure", ssp.name, validate_ssd(ssp))
    return (smoke_run(ssp, osp) if smoke else True) and ok


# =================================================================================================
# 3. smoke runs
# =================================================================================================
def _fresh_env() -> dict:
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        env.setdefault(var, "1")   # small matrices: threaded BLAS only costs time
    return env


def smoke_run(*files: Path) -> bool:
    """tools/smoke_run.py on an FMU (or the SSP and OSP files) in a fresh Python process; the
    process must also exit cleanly (status 0 after the FMUs were used)."""
    proc = subprocess.run([sys.executable, str(SMOKE), *map(str, files)], capture_output=True, text=True,
                          timeout=300, env=_fresh_env(), cwd=tempfile.gettempdir())
    text = (proc.stdout + proc.stderr).strip()
    lines = text.splitlines()
    good = proc.returncode == 0 and bool(lines) and lines[-1].startswith("smoke run ok")
    name = ", ".join(f.name for f in files)
    return _report("smoke run", name, [] if good else [f"exit status {proc.returncode}: {text}"],
                   lines[-1] if good else "")


# =================================================================================================
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-d", "--dest", type=Path, default=HERE / "dist", help="destination folder (default: dist/)")
    ap.add_argument("--only", nargs="+", choices=TARGETS, metavar="TARGET",
                    help=f"build these targets only ({', '.join(TARGETS)}; default: all)")
    ap.add_argument("--no-validate", action="store_true", help="build only (no validation, no smoke runs)")
    ap.add_argument("--no-smoke", action="store_true", help="validate the files, no smoke runs")
    ap.add_argument("--cross", action=argparse.BooleanOptionalAction, default=False,
                    help="native FMUs: also the Windows, macOS and Linux aarch64 binaries (zig; default: --no-cross, "
                         "Linux x86-64 only)")
    ap.add_argument("-j", "--jobs", type=int, default=None, help="native FMUs: compilers at a time (default: CPUs)")
    args = ap.parse_args(argv)
    targets = list(dict.fromkeys(args.only)) if args.only else list(TARGETS)
    dest = args.dest.resolve()
    try:
        kinds = [k for k in targets if k in SLAVES]
        if SYSTEM in targets:   # the system needs the FMI 2.0 FMUs: build those that are missing
            kinds += [k for k in SYSTEM_NEEDS if k not in kinds and not (dest / SLAVES[k][1]).exists()]
        fmus = build_fmus(dest, [k for k in SLAVES if k in kinds])
        if NATIVE in targets:
            from fracgear.tooling.native_build import NativeBuildError, build_native
            try:
                fmus += build_native(dest, cross=args.cross, jobs=args.jobs)
            except NativeBuildError as e:
                raise BuildError(str(e)) from None
        system_files = build_system(dest) if SYSTEM in targets else []
        if args.no_validate:
            return 0
        smoke = not args.no_smoke
        ok = validate(fmus, smoke)
        if system_files:
            ok = validate_system(*system_files, smoke=smoke) and ok
    except BuildError as e:
        print(f"build_fmu: {e}", file=sys.stderr)
        return 1
    if not ok:
        print("validation FAILED", file=sys.stderr)
        return 1
    print("all targets built and validated")
    return 0


if __name__ == "__main__":
    sys.exit(main())
