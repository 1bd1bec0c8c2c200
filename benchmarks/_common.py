"""Shared helpers of the benchmark scripts: machine/version info, timing, results files.

Timing rules (the machine is shared, so absolute times drift with the load of other jobs):
every figure is the median of repeated runs, and quantities that are compared (FMU vs trivial FMU,
1e4 vs 1e5 steps) are measured interleaved in the same process, so that a change in load hits both.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import subprocess
import time
from pathlib import Path

# small matrices (~100x100): a threaded BLAS only adds synchronisation cost; set before numpy loads
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"


def load_exact():
    """tests/exact/ (independent exact references, no fracgear import), imported by path; registered
    in sys.modules first so that the package's relative imports of its modules resolve."""
    import importlib.util
    import sys
    pkg = ROOT / "tests" / "exact"
    spec = importlib.util.spec_from_file_location("fracgear_bench_exact", pkg / "__init__.py",
                                                  submodule_search_locations=[str(pkg)])
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


def machine_info() -> dict:
    """CPU, cores, load, OS and package versions."""
    info = {"python": platform.python_version(), "platform": platform.platform(),
            "cores": os.cpu_count(), "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS")}
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                info["cpu"] = line.split(":", 1)[1].strip()
                break
        info["memory_GB"] = round(int(Path("/proc/meminfo").read_text().split()[1]) / 2 ** 20, 1)
        info["loadavg_start"] = os.getloadavg()
    except OSError:
        pass
    from importlib import metadata
    versions = {}
    for pkg in ("numpy", "scipy", "mpmath", "fmpy", "pythonfmu", "pycaputo", "fracgear"):
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            versions[pkg] = None
    info["versions"] = versions
    with contextlib.suppress(Exception):   # no git, or not a checkout: the results go without it
        info["git"] = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                                     text=True, timeout=10).stdout.strip()
    return info


def timed(fn, *args, **kwargs):
    """(seconds, result) of one call."""
    t0 = time.perf_counter()
    out = fn(*args, **kwargs)
    return time.perf_counter() - t0, out


def shown_path(path) -> str:
    """A path as the results record it: relative to the repository when inside it, else the file
    name alone (a results file names no folder of the measuring machine)."""
    path = Path(path).resolve()
    return path.relative_to(ROOT).as_posix() if path.is_relative_to(ROOT) else path.name


def save(name: str, data: dict, out_dir: Path | None = None) -> Path:
    out_dir = Path(out_dir) if out_dir else RESULTS
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{name}.json"
    path.write_text(json.dumps(data, indent=1, default=float) + "\n", encoding="utf-8")
    return path


def fmu_bench_arguments(doc: str, argv, **extra) -> tuple[argparse.Namespace, str]:
    """The options of the FMU benchmarks: --fmu, --quick | --smoke, --out, and `extra` (name ->
    default, strings); returns (arguments, mode: "full", "quick" or "smoke")."""
    ap = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--fmu", type=Path, default=ROOT / "dist" / "GearTransmission.fmu")
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--quick", action="store_true")
    g.add_argument("--smoke", action="store_true")
    ap.add_argument("--out", default=None, help="results folder (default benchmarks/results)")
    for name, default in extra.items():
        ap.add_argument(f"--{name}", default=default)
    args = ap.parse_args(argv)
    return args, "smoke" if args.smoke else ("quick" if args.quick else "full")


def finish(script: str, name: str, mode: str, results: dict, out_dir: Path | None, t_start: float) -> int:
    """Record the end load and the wall time, save `results` as <name>.json (<name>_<mode>.json
    unless mode is "full"), say where; the exit status 0."""
    results["loadavg_end"] = list(os.getloadavg())
    results["wall_time"] = time.perf_counter() - t_start
    path = save(name if mode == "full" else f"{name}_{mode}", results, out_dir)
    log(f"{script}: {results['wall_time']:.0f} s, results in {path}")
    return 0


def load(name: str, out_dir: Path | None = None) -> dict | None:
    path = (Path(out_dir) if out_dir else RESULTS) / f"{name}.json"
    return json.loads(path.read_text(encoding="utf-8")) if path.exists() else None


def log(msg: str) -> None:
    print(msg, flush=True)
