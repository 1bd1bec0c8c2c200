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
GearTransmissionNative_fmi3.fmu (C, no Python at run time; ``fracgear.tooling.native_build``: linux64 with
cc, Windows/macOS/aarch64 with zig unless ``--no-cross``).

Each Python FMU bundles its slave script, the runtime part of the ``fracgear`` package (``RUNTIME``)
and ``requirements.txt`` (the
package's runtime dependencies, for ``pythonfmu deploy``) in its ``resources/`` folder. The steps:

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
import importlib
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from fracgear.tooling import system

HERE = Path(__file__).resolve().parent
SRC = HERE / "fmu_src"
PACKAGE = SRC / "fracgear"
SMOKE = HERE / "tools" / "smoke_run.py"
# the runtime part of the package, the only one an FMU carries: the tooling (CLI, figures, sweeps,
# native build, fmpy driver) and the library driver `simulation` run around FMUs, never inside one
RUNTIME = ("__init__.py", "parameters.py", "model", "solvers", "fmi")
CACHES = ("__pycache__", "*.pyc")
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


def stage_resources(staging: Path) -> list[Path]:
    """Copy the runtime part of the fracgear package (without caches) and write requirements.txt into `staging`."""
    pkg = staging / "fracgear"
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
    """Build the FMUs named in `kinds` (keys of SLAVES) into dest with pythonfmu / pythonfmu3."""
    out = []
    dest.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="gear_resources_") as tmp:
        files = stage_resources(Path(tmp))
        for kind in kinds:
            script, fmu_name, package = SLAVES[kind]
            builder = importlib.import_module(f"{package}.builder").FmuBuilder
            with tempfile.TemporaryDirectory(prefix=f"gear_{kind}_") as out_dir:
                built = builder.build_FMU(script, dest=out_dir, project_files=files)
                target = dest / fmu_name
                shutil.move(str(built), str(target))
            print(f"built {target}")
            out.append(target)
    return out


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
    ap.add_argument("--no-cross", action="store_true", help="native FMUs: the host binary only (no zig)")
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
                fmus += build_native(dest, cross=not args.no_cross)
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
