#!/usr/bin/env python3
"""Cost of one set + doStep + get of the native GearTransmissionNative FMU, beside the
pythonfmu GearTransmission FMU and a do-nothing C FMU, in a C host and under fmpy, in one run.

    python benchmarks/bench_native.py [--steps N] [--rounds R]

Table 1 of the paper at the default tolerance (1e-6), h = 1e-5 s, the balanced load of
bench_fmu.py; one "step" is setReal(3 torques) + doStep + getReal(10 outputs).

- C host: tests/native_host.c (``bench`` mode, compiled here with cc -O2) times N steps of each
  FMU in its own process: the native FMU with an empty environment; the pythonfmu FMU with the
  environment it needs in a non-Python host (libpython preloaded by full path, PYTHONHOME = the
  base installation, PYTHONPATH = this venv's site-packages; docs/fmu.md); the do-nothing FMU
  (benchmarks/null_fmu.c, 64 Real variables copied in and out) as the floor of the calls.
- fmpy: fmpy.fmi2.FMU2Slave loops over the three FMUs in one Python process (which imports nothing
  of fracgear: the pythonfmu FMU runs its bundled copy), in alternating blocks of N/4 steps, R rounds;
  the cost is the median over the rounds, the ratio native / do-nothing that of the medians.

Results: benchmarks/results/native.json (native_quick.json, native_smoke.json; or --out DIR) and a
Markdown table on stdout (docs/performance.md, section "The native FMU"). Targets: native ≤ 3 µs in
the C host, ≤ 2x the do-nothing FMU under fmpy.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import sysconfig
import tempfile
import time
import zipfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
TAU = (100.0, 0.0, -100.0 * (72 / 51) * (73 / 19))   # balanced Table 1 load (as bench_fmu.py)
H = 1e-5
OUTPUTS = ("theta_in", "theta_mid", "theta_out", "omega_in", "omega_mid", "omega_out",
           "delta_1", "delta_2", "F_mesh_1", "F_mesh_2")
NULL_ID = "NullFmu"


def log(msg):
    print(msg, flush=True)


# --- setup (this process imports fracgear) -------------------------------------------------------
def _cc(args):
    proc = subprocess.run(["cc", *args], capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"cc {' '.join(args)} failed:\n{proc.stderr}")


def build_all(tmp: Path) -> dict:
    import fmpy
    from fmpy import read_model_description

    from fracgear.tooling import native_build
    headers = Path(fmpy.__file__).parent / "c-code"
    native = native_build.build_native(tmp / "native", cross=False, log=lambda *a: None)[0]
    proc = subprocess.run([sys.executable, str(ROOT / "build_fmu.py"), "--dest", str(tmp / "py"), "--only", "fmi2",
                           "--no-validate"], capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"build_fmu.py failed:\n{proc.stdout}{proc.stderr}")
    null_dir = tmp / "null"
    (null_dir / "binaries" / "linux64").mkdir(parents=True)
    _cc(["-std=c99", "-O2", "-fPIC", "-shared", "-isystem", str(headers), str(HERE / "null_fmu.c"),
         "-o", str(null_dir / "binaries" / "linux64" / f"{NULL_ID}.so")])
    host = tmp / "native_host"
    _cc(["-std=c99", "-O2", "-isystem", str(headers), str(ROOT / "tests" / "native_host.c"), "-ldl", "-pthread",
         "-o", str(host)])
    fmus = {}
    for key, fmu in (("native", native), ("pythonfmu", tmp / "py" / "GearTransmission.fmu")):
        d = tmp / f"unzipped_{key}"
        with zipfile.ZipFile(fmu) as z:
            z.extractall(d)
        md = read_model_description(str(d))
        vrs = {v.name: v.valueReference for v in md.modelVariables}
        fmus[key] = dict(dir=str(d), guid=md.guid, id=md.coSimulation.modelIdentifier, tau=vrs["tau_in"],
                         out=vrs["theta_in"], inputs=[vrs[k] for k in ("tau_in", "tau_mid", "tau_out")],
                         outputs=[vrs[k] for k in OUTPUTS])
        assert fmus[key]["outputs"] == list(range(fmus[key]["out"], fmus[key]["out"] + 10))
    fmus["do-nothing"] = dict(dir=str(null_dir), guid="", id=NULL_ID, tau=0, out=3, inputs=[0, 1, 2],
                              outputs=list(range(3, 13)))
    return {"fmus": fmus, "host": str(host)}


def python_host_env() -> dict:
    """What a C host needs to run a pythonfmu FMU (docs/fmu.md): libpython, the base install, site-packages."""
    libpython = Path(sysconfig.get_config_var("LIBDIR")) / sysconfig.get_config_var("LDLIBRARY")
    return {"LD_PRELOAD": str(libpython), "PYTHONHOME": sys.base_prefix,
            "PYTHONPATH": sysconfig.get_paths()["purelib"],
            "PATH": f"{Path(sys.executable).parent}:/usr/bin:/bin", "OPENBLAS_NUM_THREADS": "1"}


def c_host(setup: dict, key: str, steps: int) -> float:
    """ns per set + doStep + get of FMU `key` in the C host (median of 3 processes)."""
    f = setup["fmus"][key]
    lib = Path(f["dir"]) / "binaries" / "linux64" / f"{f['id']}.so"
    env = {}
    if key == "pythonfmu":
        env = {**python_host_env(), "FMU_RESOURCES": (Path(f["dir"]) / "resources").as_uri()}
    times = []
    for _ in range(3):
        proc = subprocess.run([setup["host"], "bench", "2", str(lib), f["guid"], str(steps), repr(H), str(f["tau"]),
                               str(f["out"]), *map(repr, TAU)], capture_output=True, text=True, env=env, timeout=600)
        line = next((x for x in proc.stdout.splitlines() if "ns per" in x), None)
        if line is None:
            raise SystemExit(f"C host on {key} failed ({proc.returncode}):\n{proc.stdout}{proc.stderr}")
        times.append(float(line.split()[0]))
    return statistics.median(times)


# --- the fmpy measurement (a separate process that imports nothing of fracgear) --------------------
def fmpy_worker(setup: dict, steps: int, rounds: int) -> dict:
    from fmpy.fmi2 import FMU2Slave
    slaves = {}
    for key, f in setup["fmus"].items():
        s = FMU2Slave(guid=f["guid"], unzipDirectory=f["dir"], modelIdentifier=f["id"], instanceName=key)
        s.instantiate()
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.setReal(f["inputs"], list(TAU))
        s.exitInitializationMode()
        slaves[key] = (s, f, [0.0])

    def block(key):
        s, f, t = slaves[key]
        set_real, do_step, get_real = s.setReal, s.doStep, s.getReal
        inputs, outputs, tau = f["inputs"], f["outputs"], list(TAU)
        time_now = t[0]
        t0 = time.perf_counter()
        for _ in range(steps):
            set_real(inputs, tau)
            do_step(time_now, H)
            get_real(outputs)
            time_now += H
        t[0] = time_now
        return (time.perf_counter() - t0) / steps * 1e9

    for key in slaves:      # warm up (the native FMU computes its propagator at the first step)
        block(key)
    per = {key: [] for key in slaves}
    for _ in range(rounds):
        for key in slaves:
            per[key].append(block(key))
    out = {key: statistics.median(v) for key, v in per.items()}
    out["ratio_rounds"] = statistics.median(a / b for a, b in zip(per["native"], per["do-nothing"], strict=True))
    sys.stdout.write(json.dumps(out) + "\n")
    sys.stdout.flush()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, help="steps per measurement (default 20000; --quick 5000, --smoke 1000)")
    ap.add_argument("--rounds", type=int, help="fmpy: alternating rounds (default 7; --quick 3, --smoke 1)")
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--quick", action="store_true")
    mode.add_argument("--smoke", action="store_true")
    ap.add_argument("--out", type=Path, help="results folder (default benchmarks/results)")
    ap.add_argument("--fmpy-worker", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    steps, rounds = (1000, 1) if args.smoke else (5000, 3) if args.quick else (20000, 7)
    args.steps = args.steps or steps
    args.rounds = args.rounds or rounds
    if args.fmpy_worker:
        return fmpy_worker(json.loads(Path(args.fmpy_worker).read_text()), args.steps, args.rounds)
    from _common import RESULTS, machine_info
    with tempfile.TemporaryDirectory(prefix="bench_native_") as tmp:
        tmp = Path(tmp)
        log("building the native, the pythonfmu and the do-nothing FMU and the C host ...")
        setup = build_all(tmp)
        (tmp / "setup.json").write_text(json.dumps(setup))
        info = machine_info()
        host = {key: c_host(setup, key, args.steps if key != "pythonfmu" else max(1000, args.steps // 10))
                for key in ("native", "do-nothing", "pythonfmu")}
        env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
        proc = subprocess.run([sys.executable, __file__, "--fmpy-worker", str(tmp / "setup.json"), "--steps",
                               str(max(1000, args.steps // 4)), "--rounds", str(args.rounds)],
                              capture_output=True, text=True, env=env, timeout=1800)
        line = proc.stdout.strip().splitlines()[-1] if proc.stdout.strip() else ""
        if not line.startswith("{"):
            raise SystemExit(f"fmpy worker failed ({proc.returncode}):\n{proc.stdout}{proc.stderr}")
        under_fmpy = json.loads(line)
    info["loadavg_end"] = os.getloadavg()
    result = {"machine": info, "steps": args.steps, "rounds": args.rounds, "c_host_ns": host,
              "fmpy_ns": {k: under_fmpy[k] for k in host},
              "fmpy_ratio_native_to_do_nothing": under_fmpy["native"] / under_fmpy["do-nothing"],
              "fmpy_ratio_median_of_rounds": under_fmpy["ratio_rounds"]}
    out = args.out or RESULTS
    out.mkdir(parents=True, exist_ok=True)
    name = "native_smoke.json" if args.smoke else "native_quick.json" if args.quick else "native.json"
    (out / name).write_text(json.dumps(result, indent=1))
    log("\n| FMU (per set + doStep + get) | C host | fmpy FMU2Slave |\n|---|---:|---:|")
    for key, label in (("native", "GearTransmissionNative (C)"), ("pythonfmu", "GearTransmission (pythonfmu)"),
                       ("do-nothing", "do-nothing C FMU")):
        log(f"| {label} | {host[key] / 1000:.2f} µs | {under_fmpy[key] / 1000:.2f} µs |")
    log(f"\nnative / do-nothing under fmpy: {result['fmpy_ratio_native_to_do_nothing']:.2f} "
        f"(median of rounds {under_fmpy['ratio_rounds']:.2f}); "
        f"load {info.get('loadavg_start')} -> {info['loadavg_end']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
