#!/usr/bin/env python3
"""Build and validate the GearTransmission co-simulation FMUs.

    python build_fmu.py                      # dist/GearTransmission.fmu (FMI 2.0) + dist/GearTransmission_fmi3.fmu
    python build_fmu.py --dest out --only fmi2
    python build_fmu.py --no-validate        # skip fmpy validate / fmutool -check / smoke run

Each FMU bundles the slave module, the ``fracgear`` package and ``requirements.txt`` (the
package's runtime dependencies, for ``pythonfmu deploy``) in its ``resources/`` folder. After
building, both FMUs are checked with ``fmpy validate`` (must report no problems), with
``fmutool -input X.fmu -check`` from fmu-manipulation-toolbox (must be compliant) and by a short
simulation in a separate Python process. Any failure exits with status 1 and says why.
"""
from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
SRC = HERE / "fmu_src"
PACKAGE = SRC / "fracgear"
SLAVES = {
    "fmi2": (SRC / "GearTransmission.py", "GearTransmission.fmu"),
    "fmi3": (SRC / "GearTransmission_fmi3.py", "GearTransmission_fmi3.fmu"),
}


class BuildError(RuntimeError):
    pass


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
    """Copy the fracgear package (without caches) and write requirements.txt into `staging`."""
    pkg = staging / "fracgear"
    shutil.copytree(PACKAGE, pkg, ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info"))
    req = staging / "requirements.txt"
    req.write_text("# runtime dependencies of the bundled fracgear package (pythonfmu deploy -f X.fmu)\n"
                   + "\n".join(runtime_requirements()) + "\n", encoding="utf-8")
    return [pkg, req]


def _build_one(kind: str, dest: Path, project_files: list[Path]) -> Path:
    script, fmu_name = SLAVES[kind]
    if str(SRC) not in sys.path:
        sys.path.insert(0, str(SRC))
    with tempfile.TemporaryDirectory(prefix=f"gear_{kind}_") as tmp:
        if kind == "fmi2":
            from pythonfmu.builder import FmuBuilder
            built = FmuBuilder.build_FMU(script, dest=tmp, project_files=project_files,
                                         canGetAndSetFMUstate=True, canSerializeFMUstate=True)
        else:
            from pythonfmu3.builder import FmuBuilder
            built = FmuBuilder.build_FMU(script, dest=tmp, project_files=project_files,
                                         canGetAndSetFMUState=True, canSerializeFMUState=True)
        target = dest / fmu_name
        dest.mkdir(parents=True, exist_ok=True)
        shutil.move(str(built), str(target))
    return target


def build(dest: Path, kinds) -> list[Path]:
    out = []
    with tempfile.TemporaryDirectory(prefix="gear_resources_") as tmp:
        files = stage_resources(Path(tmp))
        for kind in kinds:
            path = _build_one(kind, dest, files)
            print(f"built {path}")
            out.append(path)
    return out


# --- validation --------------------------------------------------------------------------------
def _tool(name: str) -> str:
    exe = Path(sys.executable).parent / name
    if exe.exists():
        return str(exe)
    found = shutil.which(name)
    if not found:
        raise BuildError(f"{name} not found (install the test extras: pip install -e '.[test]')")
    return found


def validate_fmpy(fmu: Path) -> list[str]:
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


_SMOKE = r"""
import sys, math
from fmpy import simulate_fmu
fmu = sys.argv[1]
r = simulate_fmu(fmu, stop_time=2e-4, output_interval=1e-5,
                 start_values={"tau_in": 100.0, "tau_out": -542.4})
names = r.dtype.names
assert "F_mesh_1" in names and "theta_out" in names, names
last = r[-1]
assert all(math.isfinite(float(last[n])) for n in names), last
assert abs(float(last["time"]) - 2e-4) < 1e-12
assert float(last["F_mesh_1"]) > 0.0, last
print("smoke run ok:", ", ".join(f"{n}={float(last[n]):.6g}" for n in ("omega_in", "F_mesh_1", "F_mesh_2")))
"""


def smoke_run(fmu: Path) -> tuple[bool, str]:
    """Simulate a few steps in a fresh Python process (the FMU imports the bundled fracgear)."""
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        env.setdefault(var, "1")   # small matrices: threaded BLAS only costs time
    proc = subprocess.run([sys.executable, "-c", _SMOKE, str(fmu)], capture_output=True, text=True,
                          timeout=300, env=env, cwd=tempfile.gettempdir())
    return proc.returncode == 0, (proc.stdout + proc.stderr).strip()


def validate(fmus, smoke: bool = True) -> bool:
    ok = True
    for fmu in fmus:
        problems = validate_fmpy(fmu)
        if problems:
            ok = False
            print(f"FAIL fmpy validate {fmu.name}: {len(problems)} problem(s)")
            for p in problems:
                print(f"    {p}")
        else:
            print(f"ok   fmpy validate {fmu.name}: No problems found")
        good, text = validate_fmutool(fmu)
        ok &= good
        summary = "; ".join(line.split("|", 1)[-1].strip() for line in text.splitlines()
                            if "compliant" in line or "semantic error" in line)
        print(f"{'ok  ' if good else 'FAIL'} fmutool -check {fmu.name}: {summary}")
        if not good:
            print("    " + text.replace("\n", "\n    "))
        if smoke:
            good, text = smoke_run(fmu)
            ok &= good
            print(f"{'ok  ' if good else 'FAIL'} smoke run {fmu.name}: " + (text.splitlines()[-1] if good and text else ""))
            if not good:
                print("    " + text.replace("\n", "\n    "))
    return ok


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-d", "--dest", type=Path, default=HERE / "dist", help="destination folder (default: dist/)")
    ap.add_argument("--only", choices=sorted(SLAVES), help="build one FMU only")
    ap.add_argument("--no-validate", action="store_true", help="skip validation and the smoke run")
    ap.add_argument("--no-smoke", action="store_true", help="validate the modelDescription only")
    args = ap.parse_args(argv)
    kinds = [args.only] if args.only else ["fmi2", "fmi3"]
    try:
        fmus = build(args.dest.resolve(), kinds)
        if args.no_validate:
            return 0
        if not validate(fmus, smoke=not args.no_smoke):
            print("validation FAILED", file=sys.stderr)
            return 1
    except BuildError as e:
        print(f"build_fmu: {e}", file=sys.stderr)
        return 1
    print("all FMUs built and validated")
    return 0


if __name__ == "__main__":
    sys.exit(main())
