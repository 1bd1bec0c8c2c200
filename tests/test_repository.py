"""Rules of the source tree: no sys.path edits (the package is installed editable, test
helpers come through pytest's pythonpath) and no import of another module's private name; no
module under fmu_src/ longer than 700 lines."""
import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SOURCES = sorted(p for folder in ("fmu_src", "tests", "examples", "benchmarks", "tools")
                 for p in (ROOT / folder).rglob("*.py")) + [ROOT / "build_fmu.py"]


def _tree(path):
    return ast.parse(path.read_text(encoding="utf-8"), filename=str(path))


def test_no_sys_path_edits():
    edits = []
    for path in SOURCES:
        for node in ast.walk(_tree(path)):
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                    and node.func.attr in ("insert", "append", "extend")
                    and ast.unparse(node.func.value) == "sys.path"):
                edits.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert not edits, edits


def test_no_private_names_imported_from_other_modules():
    found = []
    for path in SOURCES:
        for node in ast.walk(_tree(path)):
            if isinstance(node, ast.ImportFrom) and node.module != "__future__":
                found += [f"{path.relative_to(ROOT)}:{node.lineno} {a.name}" for a in node.names
                          if a.name.startswith("_") and not a.name.startswith("__")]
    assert not found, found


def test_modules_under_fmu_src_are_at_most_700_lines():
    long = {str(p.relative_to(ROOT)): n for p in (ROOT / "fmu_src").rglob("*.py")
            if (n := len(p.read_text(encoding="utf-8").splitlines())) > 700}
    assert not long, long
