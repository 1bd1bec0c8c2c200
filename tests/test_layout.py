"""The package's layout holds: no import circle, the machine FMUs load no numerics they do not use,
the Python FMUs carry only the runtime part of the package, and `make fmus` rebuilds on any change
of a source under fmu_src/.

The import graph is read from the sources with `ast`, every import counted wherever it stands (module
level or inside a function, relative imports resolved, `importlib.import_module` of a module's name
as the lazy public API of `fracgear/__init__.py` does it).
"""
from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "fmu_src"
PACKAGE = SRC / "fracgear"
TOOLING = ("cli", "paper", "sweep", "system", "native_build", "fmpy_driver")   # modules of fracgear.tooling
PYTHON_FMUS = ("GearTransmission.fmu", "GearTransmission_fmi3.fmu", "DriveMotor.fmu", "LoadMachine.fmu")


def module_name(path: Path) -> str:
    parts = list(path.relative_to(SRC).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def imports_of(name: str) -> set[str]:
    """The fracgear modules `name` imports, at any depth of its source."""
    path = MODULES[name]
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found: set[str] = set()

    def add(target: str) -> None:
        if target in MODULES:
            found.add(target)
        elif target.rpartition(".")[0] in MODULES:     # `from pkg.mod import name`: name is not a module
            found.add(target.rpartition(".")[0])

    uses_import_module = False
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                add(alias.name)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                base = ".".join(base + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            for alias in node.names:
                add(f"{base}.{alias.name}")            # a submodule, or a name of the module `base`
        elif (isinstance(node, ast.Attribute) and node.attr == "import_module") or \
                (isinstance(node, ast.Name) and node.id == "import_module"):
            uses_import_module = True
    if uses_import_module:   # the module names it holds as strings (absolute or relative) are what it imports lazily
        strings = [n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)]
        found |= {m for m in (package + v if v.startswith(".") else v for v in strings) if m in MODULES}
    found.discard(name)
    return found


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """A cycle of the directed graph as a list of nodes (first = last), or None."""
    state: dict[str, int] = {}           # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt]
            if nxt not in state and (cycle := visit(nxt)):
                return cycle
        path.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (cycle := visit(node)):
            return cycle
    return None


def test_the_import_graph_reads_every_kind_of_import():
    """The graph builder sees module-level, function-level, relative and import_module imports."""
    graph = {name: imports_of(name) for name in MODULES}
    assert "fracgear.model.train" in graph["fracgear.solvers"]                   # from ..model.train import
    assert "fracgear.solvers.series" in graph["fracgear.solvers.modal"]          # from . import series
    assert {"fracgear.simulation", "fracgear.tooling.sweep"} <= graph["fracgear"]   # lazy public API
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


def test_no_import_circle_among_the_package_modules():
    graph = {name: imports_of(name) for name in MODULES}
    cycle = find_cycle(graph)
    assert cycle is None, "import circle: " + " -> ".join(cycle)


CHECK_IMPORTS = """
import importlib.util, sys
for arg in sys.argv[1:]:
    if arg.endswith(".py"):
        spec = importlib.util.spec_from_file_location("slave_under_test", arg)
        spec.loader.exec_module(importlib.util.module_from_spec(spec))
    else:
        importlib.import_module(arg)
print(" ".join(sorted(m for m in ("scipy", "mpmath") if m in sys.modules)))
"""


@pytest.mark.parametrize("target", ["fracgear.fmi.machines", "DriveMotor.py", "LoadMachine.py"])
def test_the_machine_models_load_neither_scipy_nor_mpmath(target):
    """The machine FMUs import only what their models need: a fresh process importing the machine
    spec, or a machine's slave script (with pythonfmu), has loaded neither scipy nor mpmath."""
    pytest.importorskip("pythonfmu")
    arg = str(SRC / target) if target.endswith(".py") else target
    proc = subprocess.run([sys.executable, "-c", CHECK_IMPORTS, arg], capture_output=True, text=True, timeout=120,
                          cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "", f"{target} loads {proc.stdout.strip()}"


def test_the_check_sees_scipy_when_it_is_loaded():
    proc = subprocess.run([sys.executable, "-c", CHECK_IMPORTS, "fracgear.model.train"], capture_output=True,
                          text=True, timeout=120, cwd=ROOT)
    assert proc.returncode == 0 and "scipy" in proc.stdout.split(), proc.stdout + proc.stderr


@pytest.mark.parametrize("fmu", PYTHON_FMUS)
def test_python_fmus_carry_no_tooling(fmu_dir, fmu):
    """The tooling (CLI, figures, sweeps, system files, native build, fmpy driver) runs around FMUs,
    never inside one: no Python FMU carries it; each carries the runtime part of the package."""
    with zipfile.ZipFile(fmu_dir / fmu) as z:
        names = z.namelist()
    bundled = {n.split("/")[1] for n in names if n.endswith("/fmi/slave.py")}   # under its private name
    assert len(bundled) == 1 and next(iter(bundled)).startswith("_fracgear_fmu_"), bundled
    package = [n for n in names if n.startswith(f"resources/{next(iter(bundled))}/")]
    assert any(n.endswith("/__init__.py") for n in package)
    tooling = [n for n in package if "/tooling/" in n or Path(n).stem in TOOLING]
    assert not tooling, f"{fmu} carries {tooling}"


# --- no issue numbers and no paths of a machine in the project's text -------------------------------------
TEXT_ROOTS = ("fmu_src", "docs", "benchmarks", "examples", "README.md", "build_fmu.py")
SKIP_DIRS = {"__pycache__", "fracgear.egg-info", ".pytest_cache"}
ISSUE = r"issue ?#?[0-9]+"
TMP = "/tmp/"


def text_files():
    for root in TEXT_ROOTS:
        path = ROOT / root
        files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
        for p in files:
            if SKIP_DIRS.isdisjoint(p.relative_to(ROOT).parts):
                try:
                    yield p, p.read_text(encoding="utf-8")
                except UnicodeDecodeError:       # figures, FMUs: not text
                    continue


def test_no_issue_numbers_or_tmp_paths_in_sources_docs_benchmarks_and_examples():
    import re

    pattern = re.compile(f"{ISSUE}|{re.escape(TMP)}", re.IGNORECASE)
    found = [f"{p.relative_to(ROOT)}:{k}: {line.strip()[:100]}" for p, text in text_files()
             for k, line in enumerate(text.splitlines(), start=1) if pattern.search(line)]
    assert not found, f"{len(found)} lines name an issue number or a /tmp path:\n" + "\n".join(found)


# --- `make fmus` rebuilds on any change of a source --------------------------------------------------------
def make(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return subprocess.run(["make", "--no-print-directory", *args], capture_output=True, text=True, timeout=120,
                          cwd=cwd)


@pytest.fixture(scope="module")
def fresh_stamps():
    """Stamps newer than every source, so that `make -n fmus` has nothing to do unless told a file changed."""
    if shutil.which("make") is None:
        pytest.skip("needs make")
    with tempfile.TemporaryDirectory() as tmp:
        stamps = [Path(tmp) / "installed", Path(tmp) / "fmus-built"]
        for s in stamps:
            s.touch()
        yield [f"STAMP={stamps[0]}", f"FMU_STAMP={stamps[1]}"]


def sources_under_fmu_src() -> list[str]:
    return sorted(str(p.relative_to(ROOT)) for p in SRC.rglob("*") if p.suffix in (".py", ".c", ".h")
                  and SKIP_DIRS.isdisjoint(p.relative_to(ROOT).parts))


def test_fmu_deps_lists_every_python_and_c_source(fresh_stamps):
    proc = make(*fresh_stamps, "--eval", "print-fmu-deps: ; @echo $(FMU_DEPS)", "print-fmu-deps")
    assert proc.returncode == 0, proc.stderr
    deps = set(proc.stdout.split())
    missing = [f for f in sources_under_fmu_src() if f not in deps]
    assert not missing, f"FMU_DEPS misses {missing}"
    assert {"build_fmu.py", "pyproject.toml"} <= deps


def test_make_fmus_rebuilds_when_a_source_changes(fresh_stamps):
    up_to_date = make(*fresh_stamps, "-n", "fmus")
    assert up_to_date.returncode == 0 and "build_fmu.py" not in up_to_date.stdout, up_to_date.stdout
    sources = sources_under_fmu_src()
    # one file of each folder and kind: the slave scripts, each subpackage, the C sources and headers
    picks = sorted({(str(Path(f).parent), Path(f).suffix): f for f in sources}.values())
    assert any(f.endswith(".c") for f in picks) and any(f.endswith(".h") for f in picks)
    stale = [f for f in picks if "build_fmu.py --dest dist" not in make(*fresh_stamps, "-n", "-W", f, "fmus").stdout]
    assert not stale, f"`make fmus` does not rebuild after a change of {stale}"


@pytest.mark.skipif(os.name != "posix", reason="make and a POSIX shell")
def test_make_test_runs_ruff_then_the_quick_tests_and_test_all_the_slow_ones(fresh_stamps):
    """The Makefile's test targets as documented: `make test` = ruff, then pytest without the slow
    tests; `make test-all` = `make test`, then the slow tests."""
    quick = make(*fresh_stamps, "-n", "test").stdout.splitlines()
    assert "ruff check ." in quick[0] and '-m "not slow"' in quick[1] and "-n 2" in quick[1], quick
    full = make(*fresh_stamps, "-n", "test-all").stdout.splitlines()
    assert full[:2] == quick and "-m slow" in full[2], full
