"""Fixtures for the FMU tests (tests/test_fmu*.py, test_fmi_contract.py, test_cosim*.py).

The FMUs are built once per test run with ``build_fmu.py --no-validate --no-cross`` (the validators have
their own tests): the gear FMUs (Python and native, FMI 2.0 and 3.0), the companion machine FMUs and
the drive-gear-load system files (tests/test_cosim*.py). Under pytest-xdist all workers share one
build (a file lock in the common temporary directory, keyed by the run id). Set FRACGEAR_FMU_DIR to
a folder holding all of :data:`BUILT_FILES` (`make fmus` puts them into dist/) to test prebuilt
files instead.
"""
from __future__ import annotations

import contextlib
import os
import subprocess
import sys
from pathlib import Path

import pytest

from fracgear.tooling.fmpy_driver import Instance

ROOT = Path(__file__).resolve().parents[1]
FMU_FILES = {"fmi2": "GearTransmission.fmu", "fmi3": "GearTransmission_fmi3.fmu"}
NATIVE_FILES = {"fmi2": "GearTransmissionNative.fmu", "fmi3": "GearTransmissionNative_fmi3.fmu"}
MACHINE_FILES = {"drive": "DriveMotor.fmu", "load": "LoadMachine.fmu"}
SYSTEM_FILES = {"ssp": "DriveGearLoad.ssp", "osp": "OspSystemStructure.xml"}
BUILT_FILES = (*FMU_FILES.values(), *NATIVE_FILES.values(), *MACHINE_FILES.values(), *SYSTEM_FILES.values())
# Every FMU the project ships, by a short key (the ids of the any_fmu fixture)
ALL_FMUS = {"gear2": FMU_FILES["fmi2"], "gear3": FMU_FILES["fmi3"], "native2": NATIVE_FILES["fmi2"],
            "native3": NATIVE_FILES["fmi3"], "drive": MACHINE_FILES["drive"], "load": MACHINE_FILES["load"]}
ALL_FMUS_BY_FILE = {v: k for k, v in ALL_FMUS.items()}


@contextlib.contextmanager
def exclusive(lock_path: Path):
    try:
        import fcntl
    except ImportError:  # no fcntl (Windows): workers build in turn is not guaranteed; fine for CI on Linux
        yield
        return
    with open(lock_path, "a+") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _build(dest: Path) -> None:
    # --no-cross: the cross-compiled native binaries are built and checked by tests/test_native_cross.py
    proc = subprocess.run([sys.executable, str(ROOT / "build_fmu.py"), "--dest", str(dest), "--no-validate",
                           "--no-cross"], capture_output=True, text=True, cwd=ROOT)
    if proc.returncode != 0 or not all((dest / f).exists() for f in BUILT_FILES):
        pytest.fail(f"build_fmu.py failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}", pytrace=False)
    (dest / ".complete").touch()


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory) -> Path:
    """Folder with both freshly built FMUs (built once per test run)."""
    prebuilt = os.environ.get("FRACGEAR_FMU_DIR")
    if prebuilt:
        return Path(prebuilt).resolve()
    run_id = os.environ.get("PYTEST_XDIST_TESTRUNUID")
    if not run_id:   # plain pytest: one session, one build
        dest = tmp_path_factory.mktemp("fmus")
        _build(dest)
        return dest
    shared = tmp_path_factory.getbasetemp().parent / f"fmus-{run_id}"
    with exclusive(shared.parent / f"fmus-{run_id}.lock"):
        if not (shared / ".complete").exists():
            shared.mkdir(exist_ok=True)
            _build(shared)
    return shared


@pytest.fixture(scope="session")
def fmu2(fmu_dir) -> Path:
    return fmu_dir / FMU_FILES["fmi2"]


@pytest.fixture(scope="session")
def fmu3(fmu_dir) -> Path:
    return fmu_dir / FMU_FILES["fmi3"]


def built_fmu(fmu_dir: Path, name: str) -> Path:
    path = fmu_dir / name
    if not path.exists():
        pytest.fail(f"{path} does not exist (FRACGEAR_FMU_DIR={os.environ.get('FRACGEAR_FMU_DIR')!r} must hold "
                    f"all of {', '.join(BUILT_FILES)}; `make fmus` builds them into dist/)", pytrace=False)
    return path


def _built_file(files: dict, key: str):
    """A session fixture giving the built file files[key] (failing clearly when it is missing)."""
    @pytest.fixture(scope="session")
    def fixture(fmu_dir) -> Path:
        return built_fmu(fmu_dir, files[key])
    return fixture


native_fmu2 = _built_file(NATIVE_FILES, "fmi2")
native_fmu3 = _built_file(NATIVE_FILES, "fmi3")
drive_fmu = _built_file(MACHINE_FILES, "drive")
load_fmu = _built_file(MACHINE_FILES, "load")
ssp_file = _built_file(SYSTEM_FILES, "ssp")
osp_file = _built_file(SYSTEM_FILES, "osp")


@pytest.fixture(scope="session", params=sorted(MACHINE_FILES))
def machine_fmu(request, fmu_dir) -> Path:
    """Each companion FMU in turn."""
    return built_fmu(fmu_dir, MACHINE_FILES[request.param])


@pytest.fixture(scope="session", params=["fmi2", "fmi3"])
def fmu_path(request, fmu_dir) -> Path:
    """Each Python gear FMU in turn."""
    return fmu_dir / FMU_FILES[request.param]


@pytest.fixture(scope="session", params=list(ALL_FMUS))
def any_fmu(request, fmu_dir) -> Path:
    """Each of the six FMUs in turn (ids: the keys of ALL_FMUS; ALL_FMUS_BY_FILE[path.name] is the key)."""
    return built_fmu(fmu_dir, ALL_FMUS[request.param])


def load_module(path: Path, name: str):
    """Import a script (build_fmu.py, an example) as a module by its path."""
    import importlib.util
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def libcosim_initial_values(ex, idx, variables, values: dict) -> None:
    """Set start values of slave `idx` of a libcosim execution by name, with the setter of each
    value's type (variables: name -> libcosim variable description)."""
    for name, value in values.items():
        ref = variables[name].reference
        if isinstance(value, str):
            ex.string_initial_value(idx, ref, value)
        elif isinstance(value, bool):
            ex.boolean_initial_value(idx, ref, value)
        elif isinstance(value, int):
            ex.integer_initial_value(idx, ref, value)
        else:
            ex.real_initial_value(idx, ref, value)


@pytest.fixture
def open_fmu():
    """Factory: open_fmu(path, logging=True, name=...) -> fracgear.tooling.fmpy_driver.Instance; all closed at
    teardown."""
    opened: list[Instance] = []

    def factory(path, *, logging: bool = True, name: str = "gear") -> Instance:
        inst = Instance(path, logging=logging, name=name)
        opened.append(inst)
        return inst

    yield factory
    for inst in reversed(opened):
        with contextlib.suppress(Exception):    # an instance that already failed may refuse terminate
            inst.close()
