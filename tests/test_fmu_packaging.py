"""What a Python FMU brings into the importer's process, and what it needs there.

- The FMU's copy of fracgear lives under a private name of its own (build_fmu.bundled_package): after
  fmpy runs Python FMUs in a process with fracgear installed, ``fracgear`` is the installed package
  and all its modules import, also when the FMUs ran before fracgear was imported and their folders
  are gone; the copy also imports in a Dask worker that has the FMU's resources/ on its path.
- In a Python without the runtime packages (a venv with fmpy and its dependencies only) both gear
  FMUs make plain ``fmpy simulate`` exit non-zero with a message naming the missing package and the
  pip command, through the FMI logger and on stderr, and do not crash.
"""
from __future__ import annotations

import ast
import importlib.metadata
import json
import os
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest
from conftest import MACHINE_FILES, load_module

ROOT = Path(__file__).resolve().parents[1]
INSTALLED = ROOT / "fmu_src" / "fracgear" / "__init__.py"
ENV = {**{k: v for k, v in os.environ.items() if k != "PYTHONPATH"}, "OPENBLAS_NUM_THREADS": "1",
       "OMP_NUM_THREADS": "1"}
PYTHON_FMUS = ("GearTransmission.fmu", "GearTransmission_fmi3.fmu", *MACHINE_FILES.values())


def build_module():
    return load_module(ROOT / "build_fmu.py", "build_fmu")


def run_python(python, code: str, *args, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([str(python), "-c", code, *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, env=ENV, cwd=ROOT.parent)


# --- the private name ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("fmu", PYTHON_FMUS)
def test_the_fmu_carries_the_package_under_its_private_name(fmu_dir, fmu):
    model = Path(fmu).stem
    private = build_module().bundled_package(model)
    assert private.startswith("_fracgear_fmu_") and private.endswith(model)
    with zipfile.ZipFile(fmu_dir / fmu) as z:
        names = z.namelist()
        script = z.read(f"resources/{model}.py").decode()
    assert f"resources/{private}/__init__.py" in names and f"resources/{private}/fmi/slave.py" in names
    assert not any(n.startswith("resources/fracgear/") for n in names)
    imported = {node.module.split(".")[0] for node in ast.walk(ast.parse(script)) if isinstance(node, ast.ImportFrom)}
    assert private in imported and "fracgear" not in imported


def test_the_package_imports_itself_by_relative_names_only():
    """Absolute imports of fracgear inside the runtime part would reach the installed package (or fail)
    from the FMU's copy; the lazy public names are relative too."""
    build = build_module()
    found = []
    for part in build.RUNTIME:
        path = build.PACKAGE / part
        for py in ([path] if path.is_file() else sorted(path.rglob("*.py"))):
            tree = ast.parse(py.read_text(encoding="utf-8"))
            found += [f"{py.name}:{n.lineno}" for n in ast.walk(tree)
                      if isinstance(n, ast.Import) and any(a.name.split(".")[0] == "fracgear" for a in n.names)
                      or isinstance(n, ast.ImportFrom) and n.level == 0 and (n.module or "").startswith("fracgear")
                      or isinstance(n, ast.Constant) and isinstance(n.value, str) and n.value.startswith("fracgear.")]
    assert not found, found


def test_a_slave_script_must_import_fracgear_in_the_form_the_build_rewrites(tmp_path):
    build = build_module()
    good = tmp_path / "Good.py"
    good.write_text("from fracgear.fmi.bindings import FMI2\ntry:\n    from fracgear.fmi.slave import Slave\n"
                    "except ImportError:\n    pass\n")
    assert build.bundled_script(good, "_p").splitlines()[:3] == ["from _p.fmi.bindings import FMI2", "try:",
                                                                 "    from _p.fmi.slave import Slave"]
    bad = tmp_path / "Bad.py"
    bad.write_text("from fracgear.fmi.bindings import FMI2\nimport fracgear.fmi.slave\n")
    with pytest.raises(build.BuildError, match="lines \\[2\\]"):
        build.bundled_script(bad, "_p")


# --- the installed fracgear after FMUs ran in the process ---------------------------------------------------
SEQUENCE = """
import json, sys
if sys.argv[1] == "before":
    import fracgear
from fmpy import simulate_fmu
rows = []
for path in sys.argv[2:]:           # each run extracts the FMU into a folder that fmpy deletes afterwards
    start = {"omega": 10.0} if "Motor" in path or "Load" in path else {"tau_in": 100.0, "tau_out": -542.4}
    rows.append(len(simulate_fmu(path, stop_time=1e-4, output_interval=1e-5, start_values=start)))
import fracgear
import fracgear.simulation, fracgear.tooling.sweep, fracgear.tooling.system
res = fracgear.simulate(fracgear.GearTrain(), 1e-4, 1e-5, tau_in=100.0, tau_out=-542.4)
print(json.dumps({"rows": rows, "file": fracgear.__file__, "force": float(res.force[-1, 0]),
                  "copies": sorted(m for m in sys.modules if m.startswith("_fracgear_fmu_") and "." not in m)}))
"""


@pytest.mark.parametrize("when", ["before", "after"])
def test_the_installed_fracgear_stays_after_fmus_ran(fmu_dir, when):
    """Drive, both gear FMUs, load, and the FMI 2.0 gear again through fmpy.simulate_fmu, with
    fracgear imported before the FMUs or only after them: fracgear is the installed package, its
    tooling imports, and each FMU ran its own copy (the later runs after fmpy deleted the folders of
    the earlier ones)."""
    order = ["DriveMotor.fmu", "GearTransmission.fmu", "GearTransmission_fmi3.fmu", "LoadMachine.fmu",
             "GearTransmission.fmu"]
    proc = run_python(sys.executable, SEQUENCE, when, *(fmu_dir / f for f in order))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    got = json.loads(proc.stdout.splitlines()[-1])
    assert got["rows"] == [11] * len(order)
    assert Path(got["file"]) == INSTALLED and got["force"] > 0
    build = build_module()
    assert got["copies"] == sorted({build.bundled_package(Path(f).stem) for f in order})


WORKER = """
import json, sys

def probe(private):
    import importlib
    import fracgear, fracgear.tooling.sweep
    gear = importlib.import_module(private + ".fmi.gear")
    train = importlib.import_module(private).GearTrain()
    return {"fracgear": fracgear.__file__, "copy": gear.__file__, "omega": float(train.natural_frequencies()[1]),
            "path": sys.path}

if __name__ == "__main__":
    from distributed import Client, LocalCluster
    from fmpy import extract
    resources = str(extract(sys.argv[1])) + "/resources"
    sys.path.insert(0, resources)   # as pythonfmu leaves it in a process that ran the FMU; workers start with it
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \\
            Client(cluster) as client:
        print(json.dumps({"worker": client.submit(probe, sys.argv[2]).result(), "resources": resources}))
"""


def test_the_bundled_copy_and_the_installed_fracgear_both_import_in_a_dask_worker(fmu2, tmp_path):
    """A Dask worker started from a process with the FMU's resources/ first on sys.path imports the
    installed fracgear (the sweep's tasks need its tooling) and the FMU's copy by its own name."""
    pytest.importorskip("distributed")
    script = tmp_path / "worker.py"
    script.write_text(WORKER)
    private = build_module().bundled_package("GearTransmission")
    proc = subprocess.run([sys.executable, str(script), str(fmu2), private], capture_output=True, text=True,
                          timeout=180, env=ENV, cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    got = json.loads(proc.stdout.splitlines()[-1])
    worker = got["worker"]
    assert got["resources"] in worker["path"] and Path(worker["fracgear"]) == INSTALLED
    assert Path(worker["copy"]).is_relative_to(got["resources"]) and worker["omega"] == pytest.approx(5632.8, abs=0.1)


# --- a Python without the runtime packages -------------------------------------------------------------------
def distributions_of(name: str) -> dict:
    """The installed distribution `name` and those it requires (extras left out), by normalised name."""
    from packaging.requirements import Requirement
    found, todo = {}, [name]
    while todo:
        dist = importlib.metadata.distribution(todo.pop())
        key = dist.metadata["Name"].lower().replace("_", "-")
        if key in found:
            continue
        found[key] = dist
        for text in dist.requires or []:
            req = Requirement(text)
            if req.marker is None or req.marker.evaluate({"extra": ""}):
                todo.append(req.name)
    return found


@pytest.fixture(scope="session")
def fmpy_only_python(tmp_path_factory) -> Path:
    """The Python of a venv that has fmpy and what fmpy requires, and nothing else (no scipy, mpmath,
    threadpoolctl or fracgear): what `pip install fmpy` gives, made offline from this environment's
    installed distributions (each linked into a folder on the venv's path)."""
    venv = tmp_path_factory.mktemp("fmpy-only")
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    links = venv / "packages"
    links.mkdir()
    dists = distributions_of("fmpy")
    for dist in dists.values():
        for top in {Path(str(f)).parts[0] for f in dist.files or () if not str(f).startswith("..")}:
            target = Path(dist.locate_file(top))
            if top != "__pycache__" and target.exists() and not (links / top).exists():
                (links / top).symlink_to(target)
    site = next(venv.glob("lib/python*/site-packages"))
    (site / "fmpy_and_its_requirements.pth").write_text(f"{links}\n")
    python = venv / "bin" / "python"
    check = run_python(python, "import fmpy, numpy, importlib.util as u; "
                               "print([m for m in ('scipy', 'mpmath', 'threadpoolctl', 'fracgear') if u.find_spec(m)])")
    assert check.returncode == 0 and check.stdout.strip() == "[]", check.stdout + check.stderr + str(sorted(dists))
    return python


@pytest.mark.skipif(sys.platform != "linux", reason="the venv layout and the FMUs' Linux binaries")
@pytest.mark.parametrize("fmu", ["GearTransmission.fmu", "GearTransmission_fmi3.fmu"])
def test_without_scipy_plain_fmpy_simulate_names_the_package_and_the_pip_command(fmpy_only_python, fmu_dir, fmu):
    t0 = time.monotonic()
    proc = subprocess.run([str(fmpy_only_python), "-m", "fmpy", "simulate", str(fmu_dir / fmu)],
                          capture_output=True, text=True, timeout=120, env=ENV, cwd=fmu_dir)
    assert proc.returncode == 1, f"exit status {proc.returncode}:\n{proc.stdout}\n{proc.stderr}"   # no crash
    assert time.monotonic() - t0 < 60 and len(proc.stdout) + len(proc.stderr) < 20_000
    model = Path(fmu).stem
    said = (f"{model} cannot run: the Python package 'scipy' is missing in the Python that runs this FMU "
            f"({fmpy_only_python})")
    logged = [line for line in proc.stdout.splitlines() if line.startswith("[FATAL]") or said in line]
    assert any(said in line for line in logged), proc.stdout                           # the FMI logger
    assert said in proc.stderr and "pip install -r " in proc.stderr                    # stderr
    command = proc.stderr.split("pip install -r ", 1)[1].split()[0]
    assert command.endswith("/resources/requirements.txt")
    assert "scipy>=" in proc.stderr.split("pip install -r ", 1)[1]                    # what the file lists
    assert "Failed to instantiate" in proc.stderr


@pytest.mark.skipif(sys.platform != "linux", reason="the venv layout and the FMUs' Linux binaries")
def test_the_machine_fmus_need_only_numpy(fmpy_only_python, fmu_dir):
    """The drive and the load import neither scipy nor mpmath: they run with fmpy's requirements alone."""
    for fmu in MACHINE_FILES.values():
        proc = subprocess.run([str(fmpy_only_python), "-m", "fmpy", "simulate", str(fmu_dir / fmu),
                               "--start-values", "omega", "10", "--output-file", os.devnull],
                              capture_output=True, text=True, timeout=120, env=ENV, cwd=fmu_dir)
        assert proc.returncode == 0, proc.stdout + proc.stderr
