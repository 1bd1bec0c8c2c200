#!/usr/bin/env python3
"""Build and validate the GearTransmission co-simulation FMUs, the companion machine FMUs and the
drive-gear-load system files.

    python build_fmu.py                      # everything into dist/ (see below)
    python build_fmu.py --dest out --only fmi2
    python build_fmu.py --only drive load    # several targets
    python build_fmu.py --no-validate        # skip fmpy validate / fmutool -check / smoke runs

Targets (``--only``, default all): ``fmi2`` dist/GearTransmission.fmu (FMI 2.0), ``fmi3``
dist/GearTransmission_fmi3.fmu (FMI 3.0), ``drive`` dist/DriveMotor.fmu and ``load``
dist/LoadMachine.fmu (FMI 2.0), ``system`` dist/DriveGearLoad.ssp (SSP 1.0: the three FMI 2.0 FMUs
and SystemStructure.ssd) and dist/OspSystemStructure.xml (libcosim; it references the FMUs next
to it). ``system`` builds the FMUs it needs when they are not in the destination yet.

Each FMU bundles its slave module, the ``fracgear`` package and ``requirements.txt`` (the
package's runtime dependencies, for ``pythonfmu deploy``) in its ``resources/`` folder. After
building, every FMU is checked with ``fmpy validate`` (must report no problems), with
``fmutool -input X.fmu -check`` from fmu-manipulation-toolbox (must be compliant) and by a short
simulation in a separate Python process; the SSP is checked against the SSP 1.0 schema and run
for a few steps under fmpy.ssp and libcosim (SSP and OSP file), which must agree. Any failure
exits with status 1 and says why.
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
    "drive": (SRC / "DriveMotor.py", "DriveMotor.fmu"),
    "load": (SRC / "LoadMachine.py", "LoadMachine.fmu"),
}
SYSTEM = "system"                       # target: DriveGearLoad.ssp + OspSystemStructure.xml
SYSTEM_NEEDS = ("fmi2", "drive", "load")
TARGETS = (*SLAVES, SYSTEM)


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
        if kind != "fmi3":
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
    """Build the FMUs named in `kinds` (keys of SLAVES) into dest."""
    out = []
    kinds = [k for k in kinds if k in SLAVES]
    if not kinds:
        return out
    with tempfile.TemporaryDirectory(prefix="gear_resources_") as tmp:
        files = stage_resources(Path(tmp))
        for kind in kinds:
            path = _build_one(kind, dest, files)
            print(f"built {path}")
            out.append(path)
    return out


def _system_module():
    if str(SRC) not in sys.path:
        sys.path.insert(0, str(SRC))
    from fracgear import system
    return system


def build_system(dest: Path) -> list[Path]:
    """dest/DriveGearLoad.ssp (with the FMI 2.0 FMUs from dest) and dest/OspSystemStructure.xml."""
    system = _system_module()
    ssp = system.write_ssp(dest / system.SSP_FILE, dest)
    osp = system.write_osp(dest / system.OSP_FILE)
    for p in (ssp, osp):
        print(f"built {p}")
    return [ssp, osp]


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
import os, sys, math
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
sys.stdout.flush()
os._exit(0)  # skip interpreter teardown: pythonfmu 0.7.0 can crash there after an FMU was used
"""


_SMOKE_MACHINE = r"""
import os, sys, math
from fmpy import simulate_fmu
fmu, sign = sys.argv[1], float(sys.argv[2])
r = simulate_fmu(fmu, stop_time=2e-3, output_interval=1e-4, start_values={"omega": 20.0})
last = r[-1]
assert abs(float(last["time"]) - 2e-3) < 1e-12
assert math.isfinite(float(last["tau"])) and sign * float(last["tau"]) > 0.0, last
print(f"smoke run ok: tau={float(last['tau']):.6g}")
sys.stdout.flush()
os._exit(0)  # skip interpreter teardown: pythonfmu 0.7.0 can crash there after an FMU was used
"""

# A few steps of the SSP under fmpy.ssp and libcosim (SSP and OSP file); they must agree.
_SMOKE_SYSTEM = r"""
import os, sys
import numpy as np
from fmpy.ssp.simulation import simulate_ssp
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimObserver import CosimObserver
from fracgear.system import fmpy_parameter_set
ssp, osp, n = sys.argv[1], sys.argv[2], 20
r = simulate_ssp(ssp, stop_time=n * 1e-5 - 1e-12, step_size=1e-5, parameter_set=fmpy_parameter_set(ssp))
ref = np.array([r["gear.omega_in"][-1], r["drive.tau"][-1], r["load.tau"][-1]])
log_output_level(CosimLogLevel.ERROR)
for ex in (CosimExecution.from_ssp_file(ssp, step_size=10_000), CosimExecution.from_osp_config_file(osp)):
    idx = {name: ex.slave_index_from_instance_name(name) for name in ("drive", "gear", "load")}
    vr = {(c, v.name.decode()): v.reference for c, i in idx.items() for v in ex.slave_variables(i)}
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    assert ex.step(step_count=n)
    got = np.array([obs.last_real_values(idx[c], [vr[c, v]])[0]
                    for c, v in (("gear", "omega_in"), ("drive", "tau"), ("load", "tau"))])
    assert np.allclose(got, ref, rtol=1e-9, atol=0), (got, ref)
    assert ref[0] > 0.0 and ref[1] > 0.0, ref
print(f"smoke run ok: fmpy.ssp = libcosim (SSP, OSP) after {n} steps: omega_in={ref[0]:.6g} drive.tau={ref[1]:.6g}")
sys.stdout.flush()
os._exit(0)  # skip interpreter teardown: pythonfmu 0.7.0 can crash there after an FMU was used
"""


def _fresh_env() -> dict:
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        env.setdefault(var, "1")   # small matrices: threaded BLAS only costs time
    return env


def smoke_run(fmu: Path) -> tuple[bool, str]:
    """Simulate a few steps in a fresh Python process (the FMU imports the bundled fracgear)."""
    name = fmu.name
    if name == SLAVES["drive"][1]:
        args = ["-c", _SMOKE_MACHINE, str(fmu), "1"]
    elif name == SLAVES["load"][1]:
        args = ["-c", _SMOKE_MACHINE, str(fmu), "-1"]
    else:
        args = ["-c", _SMOKE, str(fmu)]
    proc = subprocess.run([sys.executable, *args], capture_output=True, text=True,
                          timeout=300, env=_fresh_env(), cwd=tempfile.gettempdir())
    return proc.returncode == 0, (proc.stdout + proc.stderr).strip()


def validate_ssd(ssp: Path) -> list[str]:
    """Problems of the SSP: SSP 1.0 schema (fmpy's copy), components, connections, FMUs present."""
    import zipfile

    from fmpy.ssp.ssd import read_ssd
    system = _system_module()
    try:
        ssd = read_ssd(str(ssp), validate=True)
    except Exception as e:  # noqa: BLE001 - report any parser/schema error
        return [f"SystemStructure.ssd: {type(e).__name__}: {e}"]
    problems = []
    names = [c.name for c in ssd.system.elements]
    if names != list(system.COMPONENTS):
        problems.append(f"components {names} != {list(system.COMPONENTS)}")
    with zipfile.ZipFile(ssp) as z:
        members = set(z.namelist())
    for comp, fmu in system.COMPONENTS.items():
        if f"resources/{fmu}" not in members:
            problems.append(f"resources/{fmu} missing from the archive")
    got = {(c.startElement, c.startConnector, c.endElement, c.endConnector) for c in ssd.system.connections}
    if got != set(system.CONNECTIONS):
        problems.append(f"connections {sorted(got)} != {sorted(system.CONNECTIONS)}")
    return problems


def validate_system(ssp: Path, osp: Path, smoke: bool = True) -> bool:
    problems = validate_ssd(ssp)
    ok = not problems
    print(f"{'ok  ' if ok else 'FAIL'} SSP 1.0 schema and structure {ssp.name}" + ("" if ok else ":"))
    for p in problems:
        print(f"    {p}")
    if smoke:
        env = _fresh_env()
        env["PYTHONPATH"] = str(SRC)   # fracgear.system (the FMUs themselves use their bundled copy)
        proc = subprocess.run([sys.executable, "-c", _SMOKE_SYSTEM, str(ssp), str(osp)], capture_output=True,
                              text=True, timeout=300, env=env, cwd=tempfile.gettempdir())
        good = proc.returncode == 0
        text = (proc.stdout + proc.stderr).strip()
        ok &= good
        print(f"{'ok  ' if good else 'FAIL'} smoke run {ssp.name}, {osp.name}: " + (text.splitlines()[-1] if good and text else ""))
        if not good:
            print("    " + text.replace("\n", "\n    "))
    return ok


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
    ap.add_argument("--only", nargs="+", choices=TARGETS, metavar="TARGET",
                    help=f"build these targets only ({', '.join(TARGETS)}; default: all)")
    ap.add_argument("--no-validate", action="store_true", help="skip validation and the smoke run")
    ap.add_argument("--no-smoke", action="store_true", help="validate the modelDescription only")
    args = ap.parse_args(argv)
    targets = list(dict.fromkeys(args.only)) if args.only else list(TARGETS)
    dest = args.dest.resolve()
    try:
        kinds = [k for k in targets if k in SLAVES]
        if SYSTEM in targets:   # the system needs the FMI 2.0 FMUs: build those that are missing
            kinds += [k for k in SYSTEM_NEEDS if k not in kinds and not (dest / SLAVES[k][1]).exists()]
        fmus = build(dest, [k for k in TARGETS if k in kinds])
        system_files = build_system(dest) if SYSTEM in targets else []
        if args.no_validate:
            return 0
        ok = validate(fmus, smoke=not args.no_smoke)
        if system_files:
            ok &= validate_system(*system_files, smoke=not args.no_smoke)
        if not ok:
            print("validation FAILED", file=sys.stderr)
            return 1
    except BuildError as e:
        print(f"build_fmu: {e}", file=sys.stderr)
        return 1
    print("all targets built and validated")
    return 0


if __name__ == "__main__":
    sys.exit(main())
