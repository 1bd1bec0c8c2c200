"""The native GearTransmissionNative FMUs: built from fmu_src/native by
fracgear.tooling.native_build (zig, glibc 2.17), run by fmpy and by a small C importer
(tests/native_host.c, compiled here with the system cc, or zig's without one, and the FMI headers
fmpy ships) in a process with an empty environment.

Numbers are checked against the Python memory solver (fracgear.simulate / make_stepper, ≤ 1e-12
relative at the default tolerance and at 1e-9, see RTOL_PYTHON) and against the exact
solutions of tests/exact/ on the cases of tests/solver_cases.py (1e-6 at the default tolerance,
1e-9 at tolerance 1e-9, EXACT_BOUND); with a nonlinear mesh (backlash, stiffness wave, transmission
error) against fracgear's ContactStepper (≤ 1e-9 relative, RTOL_MESH), contact states equal. Error
measure: max over the grid of |FMU − reference| divided by the largest |reference| of each quantity
(θ, ω, δ, F, mesh frequency, dynamic factor).
"""
from __future__ import annotations

import math
import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from solver_cases import CASES, QUANTITIES, TORQUE, exact_response

from fracgear import GearTrain, simulate
from fracgear.fmi.bindings import FMI2, FMI3
from fracgear.fmi.gear import GEAR
from fracgear.solvers import make_stepper
from fracgear.solvers.base import MESH_OUTPUT_NAMES, OUTPUT_NAMES
from fracgear.tooling import native_build

HERE = Path(__file__).resolve().parent
FMI_HEADERS = native_build.fmi_headers()
VERSIONS = ("2.0", "3.0")
N_STEPS, DT = 200, 1e-5
GROUPS = {"theta": slice(0, 3), "omega": slice(3, 6), "delta": slice(6, 8), "force": slice(8, 10)}
# Both steppers are in the modal form; the native FMU's eigendecomposition gets two Newton steps and
# is within 1.5e-14 of a 34-digit reference of the same system over 200 steps, the library's (numpy's
# eig) within 5.9e-13 (alpha_0.1 at 1e-6) and 2.5e-12 (alpha_0.1 at 1e-9). Measured native vs
# library over CASES (200 steps): at most 8e-14 but for alpha_0.1: 5.9e-13 at 1e-6, 2.5e-12 at 1e-9.
RTOL_PYTHON = {1e-6: 1e-12, 1e-9: 1e-12}
EXACT_BOUND = {1e-6: 1e-6, 1e-9: 1e-9}   # against the exact solutions, per tolerance
# the compiler of the test programs: the system cc, or zig's where there is none
ZIG = native_build.zig_command()
CC = native_build.system_cc() or ([*ZIG, "cc"] if ZIG else ["cc"])


# =================================================================================================
# fixtures: the two FMUs (host binary only; tests/test_native_cross.py covers zig) and the C host
# =================================================================================================
@pytest.fixture(scope="session")
def native_build_log(tmp_path_factory) -> tuple[Path, list[str]]:
    """The folder of the two FMUs and the lines the build logged."""
    dest, lines = tmp_path_factory.mktemp("native"), []
    native_build.build_native(dest, cross=False, log=lines.append)
    return dest, lines


@pytest.fixture(scope="session")
def native_dir(native_build_log) -> Path:
    return native_build_log[0]


def fmu_path(native_dir: Path, version: str) -> Path:
    return native_dir / native_build.FMU_NAMES[version]


@pytest.fixture(scope="session")
def unpacked(native_dir) -> dict:
    out = {}
    for v in VERSIONS:
        d = native_dir / f"unpacked_{v[0]}"
        with zipfile.ZipFile(fmu_path(native_dir, v)) as z:
            z.extractall(d)
        out[v] = d
    return out


def binary(unpacked_dir: Path, version: str) -> Path:
    folder = native_build.HOST.fmi2 if version == "2.0" else native_build.HOST.fmi3
    return unpacked_dir / "binaries" / folder / (native_build.MODEL_IDENTIFIER + native_build.HOST.suffix)


def token(unpacked_dir: Path) -> str:
    md = read_model_description(str(unpacked_dir))
    return md.guid if md.fmiVersion == "2.0" else md.instantiationToken


def build_host(exe: Path) -> Path:
    """tests/native_host.c compiled (CC) into `exe`."""
    proc = subprocess.run([*CC, "-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror", "-O2", "-isystem",
                           str(FMI_HEADERS), str(HERE / "native_host.c"), "-ldl", "-pthread", "-o", str(exe)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return exe


@pytest.fixture(scope="session")
def host(tmp_path_factory) -> Path:
    return build_host(tmp_path_factory.mktemp("host") / "native_host")


def vr(version: str, name: str) -> int:
    names = [v.name for v in native_build.variables()]
    return names.index(name) + (FMI2 if version == "2.0" else FMI3).vr_offset


def host_args(mode, version, lib, tok, n=N_STEPS, dt=DT, tau=TORQUE, params=None):
    args = [mode, version[0], str(lib), tok, str(n), repr(dt), str(vr(version, "tau_in")),
            str(vr(version, "theta_in")), *(repr(float(t)) for t in tau)]
    return args + [f"{vr(version, k)}={float(x)!r}" for k, x in (params or {}).items()]


def run_host(exe, *args, wrapper=(), check=True) -> subprocess.CompletedProcess:
    """The host in a process with an empty environment (no Python, no PATH)."""
    proc = subprocess.run([*wrapper, str(exe), *map(str, args)], capture_output=True, text=True, env={},
                          timeout=600)
    if check:
        assert proc.returncode == 0, proc.stderr
    return proc


def host_outputs(exe, *args, **kw) -> np.ndarray:
    """(n, 11): t and the 10 outputs after each step."""
    return np.loadtxt(run_host(exe, *args, **kw).stdout.splitlines(), delimiter=",", ndmin=2)


def rel_errors(got: np.ndarray, ref: np.ndarray) -> dict:
    return {q: float(np.abs(got[:, s] - ref[:, s]).max() / np.abs(ref[:, s]).max()) for q, s in GROUPS.items()}


def python_outputs(train, tol, n=N_STEPS, dt=DT) -> np.ndarray:
    r = simulate(train, n * dt, dt, *TORQUE, solver="memory", tolerance=tol)
    return np.hstack([r.theta, r.omega, r.delta, r.force])[1:]


# =================================================================================================
# the binary and the modelDescription
# =================================================================================================
@pytest.mark.parametrize("version", VERSIONS)
def test_binary_needs_no_python(unpacked, version):
    lib = binary(unpacked[version], version)
    ldd = subprocess.run(["ldd", str(lib)], capture_output=True, text=True).stdout
    assert "python" not in ldd.lower(), ldd
    undefined = subprocess.run(["nm", "-D", "--undefined-only", str(lib)], capture_output=True, text=True).stdout
    assert undefined.strip() and not re.search(r"\b_?Py", undefined), undefined
    dynamic = subprocess.run(["readelf", "-d", str(lib)], capture_output=True, text=True).stdout
    needed = set(re.findall(r"\(NEEDED\)\s+Shared library: \[([^\]]+)\]", dynamic))
    assert needed and {n.split(".so")[0] for n in needed} <= {"libm", "libc"}, needed
    exported = subprocess.run(["nm", "-D", "--defined-only", str(lib)], capture_output=True, text=True).stdout
    functions = [line.split()[-1] for line in exported.splitlines() if len(line.split()) == 3]
    prefix = "fmi2" if version == "2.0" else "fmi3"
    assert functions and all(s.startswith(prefix) for s in functions), functions


GLIBC = tuple(int(x) for x in native_build.GLIBC.split("."))
# the double functions of <math.h> that zig's compiler_rt defines too (weak, hidden): linked into a
# binary they take the place of the C library's and round differently
COMPILER_RT_MATH = ("cos", "exp", "exp2", "log", "log10", "log2", "sin", "sincos", "tan")


def glibc_versions(lib: Path) -> list[str]:
    """The GLIBC_* symbol versions `lib` needs, as `readelf -V` lists them."""
    text = subprocess.run(["readelf", "-V", "-W", str(lib)], capture_output=True, text=True, check=True).stdout
    return sorted(set(re.findall(r"Name: GLIBC_(\S+)", text)))


def math_called() -> set[str]:
    """The functions of COMPILER_RT_MATH that the C sources call (comments left out)."""
    text = "".join(p.read_text() for p in sorted(native_build.SOURCE_DIR.glob("*.c")))
    code = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
    return {f for f in COMPILER_RT_MATH if re.search(rf"(?<![\w.]){f}\s*\(", code)}


def imported(lib: Path) -> set[str]:
    """The names of the functions `lib` takes from other libraries (nm -D --undefined-only)."""
    text = subprocess.run(["nm", "-D", "--undefined-only", str(lib)], capture_output=True, text=True,
                          check=True).stdout
    return {line.split()[-1].split("@")[0] for line in text.splitlines() if line.strip()}


def check_linux_binary(lib: Path) -> None:
    """`lib` loads with glibc 2.17 (no symbol version above GLIBC_2.17) and takes the math it calls
    (exp, log, log2, sin, cos, ...) from the C library, not from a compiler runtime."""
    versions = glibc_versions(lib)
    assert versions and all(re.fullmatch(r"[0-9.]+", v) for v in versions), versions
    assert max(tuple(map(int, v.split("."))) for v in versions) <= GLIBC, versions
    called = math_called()
    assert {"exp", "log", "sin", "cos"} <= called
    assert called <= imported(lib), (called, imported(lib))


@pytest.mark.skipif(ZIG is None, reason="ziglang not installed: the host binary is built with cc")
@pytest.mark.parametrize("version", VERSIONS)
def test_linux_binary_needs_glibc_2_17_and_its_libm(unpacked, version):
    check_linux_binary(binary(unpacked[version], version))


@pytest.mark.parametrize("version", VERSIONS)
def test_fmpy_validate_and_fmutool(native_dir, version):
    fmu = fmu_path(native_dir, version)
    tools = Path(sys.executable).parent
    proc = subprocess.run([str(tools / "fmpy"), "validate", str(fmu)], capture_output=True, text=True)
    assert proc.returncode == 0 and "No problems found" in proc.stdout, proc.stdout + proc.stderr
    proc = subprocess.run([str(tools / "fmutool"), "-input", str(fmu), "-check"], capture_output=True, text=True)
    text = proc.stdout + proc.stderr
    assert f"seems to be compliant with FMI-{version[0]}" in text and "No semantic error" in text, text


@pytest.mark.parametrize("version", VERSIONS)
def test_same_variables_as_the_python_fmu(unpacked, version):
    """Names, causality, variability, units, display units, ranges, descriptions, start values and the
    DefaultExperiment of GearTransmission.fmu (its modelDescription as the package writes it); only
    the solver is restricted to "memory"."""
    from fracgear.fmi.model_description import model_description, to_bytes
    binding = FMI2 if version == "2.0" else FMI3
    python_md = unpacked[version].parent / f"python_md_{version[0]}.xml"
    python_md.write_bytes(to_bytes(model_description(GEAR, binding, guid="{0}", generation_tool="test")))
    ref = read_model_description(str(python_md), validate=False)
    md = read_model_description(str(unpacked[version]))
    assert md.coSimulation.modelIdentifier == "GearTransmissionNative"
    assert md.coSimulation.needsExecutionTool is False
    assert md.coSimulation.canHandleVariableCommunicationStepSize is True
    fields = ("name", "valueReference", "causality", "variability", "initial", "type", "unit", "displayUnit",
              "min", "max", "start")
    def table(m):
        return [tuple(getattr(v, f, None) for f in fields) + (v.description,) for v in m.modelVariables]
    got, want = table(md), table(ref)
    assert len(got) == len(want)
    for g, w in zip(got, want):
        if g[0] == "solver":
            assert g[:-1] == w[:-1] and g[-1].startswith("solver: 'memory'") and "modal" not in g[-1], (g, w)
        else:
            assert g == w
    de, rde = md.defaultExperiment, ref.defaultExperiment
    assert (de.startTime, de.stopTime, de.stepSize) == (rde.startTime, rde.stopTime, rde.stepSize)
    assert [u.name for u in md.unitDefinitions] == [u.name for u in ref.unitDefinitions]


def test_generated_header_matches_the_table(unpacked):
    """gear_variables.h/.c shipped in the FMU list every variable of the table with its value reference."""
    header = (unpacked["2.0"] / "sources" / "gear_variables.h").read_text()
    source = (unpacked["2.0"] / "sources" / "gear_variables.c").read_text()
    for k, v in enumerate(native_build.variables()):
        assert f"#define GEAR_VAR_{v.name} {k}\n" in header
        assert f'{{"{v.name}", ' in source
    assert f"#define GEAR_NVARS {len(native_build.variables())}" in header


# the struct and the key as the C code fills them: the value table holds k + 0.25 in variable k
PARAMETER_PROBE = r"""
#include <stdio.h>
#include <string.h>

#include "gear_parameters.h"
#include "gear_variables.h"

int main(void)
{
    double values[GEAR_NVARS], key[GEAR_N_STRUCT], fields[sizeof(GearParameters) / sizeof(double)];
    GearParameters p;
    size_t i;
    for (i = 0; i < GEAR_NVARS; i++)
        values[i] = (double)i + 0.25;
    gear_parameters_of(values, &p);
    gear_structure(&p, key);
    memcpy(fields, &p, sizeof fields);
    printf("%u %u\n", (unsigned)(sizeof p % sizeof(double)), (unsigned)GEAR_N_STRUCT);
    for (i = 0; i < sizeof fields / sizeof fields[0]; i++)
        printf("%s%.17g", i ? " " : "", fields[i]);
    printf("\n");
    for (i = 0; i < GEAR_N_STRUCT; i++)
        printf("%s%.17g", i ? " " : "", key[i]);
    printf("\n");
    return 0;
}
"""


def test_generated_parameters_and_structural_key_cover_the_table(unpacked, tmp_path):
    """gear_parameters.h/.c, generated from the Python table: GearParameters holds every number among
    the table's parameters and the torque inputs (their values at initialisation), each read from its
    own variable, once, and nothing else; the structural key is what the system depends on, the
    Python FMU's model settings (TRAIN_PARAMETERS: PARAMETERS, MESH_PARAMETERS, MESH_SWITCHES,
    LOSS_PARAMETERS; tolerance, event_tolerance, steps_per_mesh_cycle), GEAR_N_STRUCT of them."""
    from fracgear.model.train import TRAIN_PARAMETERS
    from fracgear.solvers.settings import EVENT_TOLERANCE, STEPS_PER_MESH_CYCLE, TOLERANCE
    src = unpacked["2.0"] / "sources"
    for name in (*native_build.GENERATED_HEADERS, *native_build.GENERATED_SOURCES):
        first = (src / name).read_text().splitlines()[0]
        assert "Generated by fracgear.tooling.native_build" in first and "do not edit" in (src / name).read_text()
    (tmp_path / "probe.c").write_text(PARAMETER_PROBE)
    exe = tmp_path / "probe"
    proc = subprocess.run([*CC, "-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror", "-I", str(src),
                           str(tmp_path / "probe.c"), str(src / "gear_parameters.c"), str(src / "gear_variables.c"),
                           "-o", str(exe)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    head, fields, key = run_host(exe).stdout.splitlines()
    names = [v.name for v in native_build.variables()]

    def read(line):
        ks = [float(x) - 0.25 for x in line.split()]
        assert all(k == int(k) and 0 <= k < len(names) for k in ks), line   # every entry some variable's value
        return [names[int(k)] for k in ks]

    assert head.split()[0] == "0"                                             # doubles only
    got = read(fields)
    want = [v.name for v in native_build.variables()
            if v.role == "input" or (v.role == "parameter" and v.kind != "string")]
    assert len(got) == len(set(got)) and sorted(got) == sorted(want)
    want_key = [p.name for p in (*TRAIN_PARAMETERS, TOLERANCE, EVENT_TOLERANCE, STEPS_PER_MESH_CYCLE)]
    assert read(key) == want_key and int(head.split()[1]) == len(want_key)


def test_generated_constants_are_the_python_ones(unpacked):
    """gear_constants.h: each constant as its Python definition has it, and each used by the C sources."""
    from fracgear.solvers import base, kernels
    from fracgear.solvers.contact import ContactStepper
    from fracgear.solvers.memory import MemoryCore
    text = (unpacked["2.0"] / "sources" / "gear_constants.h").read_text()
    defined = {m[1]: float(m[2]) for m in re.finditer(r"^#define (GEAR_\w+) (\S+)$", text, re.M)}
    assert defined == {name: float(value) for name, value, _ in native_build.constants()}
    assert defined["GEAR_FASTEST_FLOOR"] == MemoryCore.FASTEST_FLOOR
    assert defined["GEAR_MAX_PIECES"] == ContactStepper.MAX_PIECES
    assert defined["GEAR_HUGE"] == base.HUGE
    assert (defined["GEAR_ALPHA_EDGE_0"], defined["GEAR_ALPHA_EDGE_1"]) == (kernels.ALPHA_EDGE_0, kernels.ALPHA_EDGE_1)
    assert defined["GEAR_FMI3_VR_OFFSET"] == FMI3.vr_offset and defined["GEAR_N_OUTPUTS"] == len(OUTPUT_NAMES)
    assert (defined["GEAR_STEP_RELATIVE"], defined["GEAR_STEP_ULPS"]) == (1e-6, 16.0)   # Slave._do_step
    sources = "".join(p.read_text() for p in native_build.SOURCE_DIR.glob("*.[ch]"))
    assert [name for name in defined if not re.search(rf"\b{name}\b", sources)] == []
    # the tables: initialiser lists, each the Python values to the bit (repr), each used
    for name, values, _ in native_build.array_constants():
        listed = re.search(rf"^#define {name} \{{(.*)\}}$", text, re.M)
        assert listed and [float(x) for x in listed[1].split(", ")] == values and re.search(rf"\b{name}\b", sources)
    assert native_build.array_constants()[0][1][25] == 1.0 / math.factorial(25)


def _c_call_graph(files: dict[str, str]) -> dict[str, set[str]]:
    """{.c file: the .c files whose functions it calls}, by regex over the sources: comments and
    string literals dropped, a definition is a line starting `type name(parameters) {` that is not
    static, a call is `name(` of a function defined in another file."""
    def code(text):
        text = re.sub(r"/\*.*?\*/|//[^\n]*", " ", text, flags=re.S)
        return re.sub(r'"(?:\\.|[^"\\])*"', '""', text)

    texts = {name: code(text) for name, text in files.items()}
    definition = re.compile(r"^(?!static\b)[A-Za-z_][\w \t*]*?\b([A-Za-z_]\w*)\s*\([^;{}]*\)\s*\{", re.M)
    where = {m[1]: name for name, text in texts.items() for m in definition.finditer(text)}
    return {name: {where[f] for f in re.findall(r"\b([A-Za-z_]\w*)\s*\(", text) if where.get(f, name) != name}
            for name, text in texts.items()}


def test_c_files_do_not_call_each_other(unpacked):
    """No function defined in one .c file is called from a .c file that it itself calls; beyond that
    the calls follow the layers (native_build.SOURCES, fmu_src/native/README.md): a file calls only
    files before it and the generated ones, which call nothing; the FMI layers call only
    gear_instance.c and gear_state.c."""
    files = {p.name: p.read_text() for v in VERSIONS for p in (unpacked[v] / "sources").glob("*.c")}
    graph = _c_call_graph(files)
    assert sorted(graph) == sorted((*native_build.MODEL_SOURCES, *native_build.LAYER.values()))
    assert {"gear_linear.c", "gear_contact.c"} <= graph["gear_system.c"]   # the regex sees the calls
    mutual = sorted((a, b) for a in graph for b in graph[a] if a in graph[b])
    assert mutual == []
    order = native_build.SOURCES
    for name, callees in graph.items():
        if name in order:
            wrong = [c for c in callees if c in order and order.index(c) >= order.index(name)]
        elif name in native_build.GENERATED_SOURCES:
            wrong = sorted(callees)
        else:
            wrong = sorted(callees - {"gear_instance.c", "gear_state.c"})
        assert wrong == [], (name, wrong)


# =================================================================================================
# FMI behaviour
# =================================================================================================
@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("name, value, message", [
    ("alpha_1", "1.5", "alpha_1 = 1.5 is out of range; valid range [0, 1]"),
    ("backlash_1", "-1", "backlash_1 = -1.0 is out of range; valid range [0, 0.001] m"),
    ("mesh_phase_2", "1", "mesh_phase_2 = 1.0 is out of range; valid range [0, 1)"),
    ("steps_per_mesh_cycle", "0", "steps_per_mesh_cycle = 0 is out of range; valid range integer in [1, 4096]"),
    ("solver", "modal", "solver = 'modal' is unknown; valid values: memory (the 'modal' and 'reference' solvers "
                        "are in the Python FMU GearTransmission.fmu)"),
])
def test_invalid_parameter_fails_initialisation_under_plain_fmpy(native_dir, version, tmp_path, name, value, message):
    proc = subprocess.run([str(Path(sys.executable).parent / "fmpy"), "simulate", str(fmu_path(native_dir, version)),
                           "--start-values", name, value], capture_output=True, text=True, cwd=tmp_path)
    text = proc.stdout + proc.stderr
    assert proc.returncode == 1, text
    assert f"invalid parameters: {message}" in text, text
    assert "ExitInitializationMode failed" in text, text


@pytest.mark.parametrize("version", VERSIONS)
def test_invalid_solver_and_tolerance_named(unpacked, host, version):
    tok = token(unpacked[version])
    lib = binary(unpacked[version], version)
    proc = run_host(host, *host_args("run", version, lib, tok, n=1, params={"tolerance": 0.5}), check=False)
    assert proc.returncode == 1
    assert "tolerance = 0.5 is out of range; valid range [1e-12, 0.01]" in proc.stderr, proc.stderr
    proc = run_host(host, *host_args("run", version, lib, tok, n=1, params={"J_1": -1.0, "c_2": 0.0}), check=False)
    assert "J_1 = -1.0 is out of range; valid range (0, inf) kg.m2" in proc.stderr, proc.stderr
    assert "c_2 = 0.0 is out of range; valid range (0, inf) N/m" in proc.stderr, proc.stderr


@pytest.mark.parametrize("version", VERSIONS)
def test_host_equals_fmpy_bit_for_bit(native_dir, unpacked, host, version):
    """The C host (bare environment) and fmpy's simulate_fmu make the same calls (t_k = k dt, steps
    t_{k+1} − t_k, which vary in the last bits) and get the same numbers to the last bit."""
    n = 300
    got = host_outputs(host, *host_args("run", version, binary(unpacked[version], version), token(unpacked[version]),
                                        n=n))
    r = simulate_fmu(str(fmu_path(native_dir, version)), stop_time=n * DT, output_interval=DT,
                     start_values=dict(zip(("tau_in", "tau_mid", "tau_out"), TORQUE)))
    names = ("theta_in", "theta_mid", "theta_out", "omega_in", "omega_mid", "omega_out", "delta_1", "delta_2",
             "F_mesh_1", "F_mesh_2")
    ref = np.column_stack([r["time"]] + [r[k] for k in names])[1:]
    assert ref.shape == got.shape
    assert np.array_equal(got, ref), np.abs(got - ref).max()


@pytest.mark.parametrize("version", VERSIONS)
def test_fmu_state_replay_is_bit_identical(unpacked, host, version):
    """Serialise at N/2, step on; a fresh instance refuses truncated copies of the state and survives
    copies with flipped bytes; restored, it replays the same bits (C host)."""
    proc = run_host(host, *host_args("state", version, binary(unpacked[version], version), token(unpacked[version]),
                                     n=400, params={"alpha_2": 0.3}))
    assert proc.stdout.startswith("identical"), proc.stdout


@pytest.mark.parametrize("version", VERSIONS)
def test_instances_in_parallel_threads_are_independent(unpacked, host, version):
    """Four instances stepping at the same time in four threads give what they give one by one."""
    proc = run_host(host, *host_args("threads", version, binary(unpacked[version], version), token(unpacked[version]),
                                     n=300, params={"alpha_1": 0.4}))
    assert proc.stdout.strip() == "identical", proc.stdout


_REPLAY = r"""
import sys, numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave
fmu, blob, n0, n1, dt = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), float(sys.argv[5])
md = read_model_description(fmu)
d = extract(fmu)
vrs = {v.name: v.valueReference for v in md.modelVariables}
cls = FMU2Slave if md.fmiVersion == "2.0" else FMU3Slave
s = cls(guid=md.guid if md.fmiVersion == "2.0" else md.instantiationToken, unzipDirectory=d,
        modelIdentifier=md.coSimulation.modelIdentifier, instanceName="replay")
s.instantiate()
data = open(blob, "rb").read()
state = s.deserializeFMUState(data) if md.fmiVersion == "3.0" else s.deSerializeFMUstate(data)
(s.setFMUState if md.fmiVersion == "3.0" else s.setFMUstate)(state)
out = []
outs = [vrs[k] for k in ("theta_in", "omega_out", "delta_1", "F_mesh_1", "F_mesh_2")]
get = s.getFloat64 if md.fmiVersion == "3.0" else s.getReal
for k in range(n0, n1):
    s.doStep(k * dt, (k + 1) * dt - k * dt)
    out.append(get(outs))
np.save(sys.argv[6], np.array(out))
"""


@pytest.mark.parametrize("version", VERSIONS)
def test_fmu_state_restored_in_another_process(native_dir, version, tmp_path):
    """fmpy: serialise after 150 steps, run to 300; another Python process restores the bytes into a
    fresh instance and replays the same steps: bit-identical outputs."""
    three = version == "3.0"
    fmu = fmu_path(native_dir, version)
    s, vrs = _slave(native_dir, version, "orig")
    set_real, get_real = (s.setFloat64, s.getFloat64) if three else (s.setReal, s.getReal)
    set_real([vrs["tau_in"], vrs["tau_out"], vrs["alpha_1"]], [120.0, -400.0, 0.7])
    s.exitInitializationMode()
    dt, n0, n1 = 1e-5, 150, 300
    for k in range(n0):
        s.doStep(k * dt, (k + 1) * dt - k * dt)
    state = s.getFMUState() if three else s.getFMUstate()
    blob = s.serializeFMUState(state) if three else s.serializeFMUstate(state)
    (tmp_path / "state.bin").write_bytes(bytes(blob))
    outs = [vrs[k] for k in ("theta_in", "omega_out", "delta_1", "F_mesh_1", "F_mesh_2")]
    ref = []
    for k in range(n0, n1):
        s.doStep(k * dt, (k + 1) * dt - k * dt)
        ref.append(get_real(outs))
    s.terminate()
    s.freeInstance()
    proc = subprocess.run([sys.executable, "-c", _REPLAY, str(fmu), str(tmp_path / "state.bin"), str(n0), str(n1),
                           repr(dt), str(tmp_path / "replay.npy")], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert np.array_equal(np.load(tmp_path / "replay.npy"), np.array(ref))


def _slave(native_dir, version, name="gear"):
    from fmpy import extract
    from fmpy.fmi2 import FMU2Slave
    from fmpy.fmi3 import FMU3Slave
    fmu = fmu_path(native_dir, version)
    md = read_model_description(str(fmu))
    three = version == "3.0"
    s = (FMU3Slave if three else FMU2Slave)(guid=md.instantiationToken if three else md.guid,
                                            unzipDirectory=extract(str(fmu)),
                                            modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    s.instantiate()
    _enter_initialisation(s, three)
    return s, {v.name: v.valueReference for v in md.modelVariables}


def _enter_initialisation(s, three: bool):
    if three:
        s.enterInitializationMode(startTime=0.0)
    else:
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()


@pytest.mark.parametrize("version", VERSIONS)
def test_rejected_steps_leave_the_state_unchanged(native_dir, version):
    """Non-finite torques, non-finite, zero or negative step sizes, a step from the wrong time: doStep
    refuses (Error) and the next good step gives the result of a run without the refused ones."""
    from fmpy.fmi1 import FMICallException
    three = version == "3.0"
    a, vrs = _slave(native_dir, version, "a")
    b, _ = _slave(native_dir, version, "b")
    tau = [vrs["tau_in"], vrs["tau_mid"], vrs["tau_out"]]
    outs = [vrs[k] for k in ("theta_in", "omega_in", "delta_1", "delta_2", "F_mesh_1", "F_mesh_2")]
    for s in (a, b):
        (s.setFloat64 if three else s.setReal)(tau, list(TORQUE))
        s.exitInitializationMode()
    set_a, get_a = (a.setFloat64, a.getFloat64) if three else (a.setReal, a.getReal)
    get_b = b.getFloat64 if three else b.getReal
    t = 0.0
    for _ in range(20):
        a.doStep(t, DT)
        b.doStep(t, DT)
        t += DT
    before = get_a(outs)

    def state_bytes():
        st = a.getFMUState() if three else a.getFMUstate()
        blob = bytes(a.serializeFMUState(st) if three else a.serializeFMUstate(st))
        a.freeFMUState(st) if three else a.freeFMUstate(st)
        return blob

    saved = state_bytes()
    for bad_tau in (float("nan"), float("inf"), 1e308):     # 1e308: the result would overflow
        set_a(tau, [bad_tau, 0.0, -bad_tau])
        with pytest.raises(FMICallException, match="status 3"):
            a.doStep(t, DT)
        assert get_a(outs) == before
    set_a(tau, list(TORQUE))
    for bad_h in (float("nan"), float("inf"), 0.0, -DT):
        with pytest.raises(FMICallException, match="status 3"):
            a.doStep(t, bad_h)
        assert get_a(outs) == before
    with pytest.raises(FMICallException, match="status 3"):
        a.doStep(t + 5 * DT, DT)
    set_a(tau, [1e308, 0.0, -1e308])
    with pytest.raises(FMICallException, match="status 3"):
        a.doStep(t, DT)
    set_a(tau, list(TORQUE))
    assert state_bytes() == saved     # the whole FMU state, byte for byte
    for _ in range(20):
        a.doStep(t, DT)
        b.doStep(t, DT)
        t += DT
    assert get_a(outs) == get_b(outs)
    for s in (a, b):
        s.terminate()
        s.freeInstance()


@pytest.mark.parametrize("version", VERSIONS)
def test_a_step_needing_too_many_internal_steps_is_refused(native_dir, version):
    """A stiffness wave at 1000 rad/s needs 2^18 internal steps for h = 1 s: Error with a message,
    state unchanged (a short step then gives what a fresh instance gives), as the library refuses it."""
    from fmpy.fmi1 import FMICallException
    three = version == "3.0"
    u0 = GearTrain().rigid_mode
    start = {"stiffness_ratio_1": 1.5, "omega_in_0": 1000.0, "omega_mid_0": 1000.0 * u0[1],
             "omega_out_0": 1000.0 * u0[2]}
    runs = []
    for name, refuse in (("refusing", True), ("fresh", False)):
        s, vrs = _slave(native_dir, version, name)
        (s.setFloat64 if three else s.setReal)([vrs[k] for k in start], list(start.values()))
        s.exitInitializationMode()
        if refuse:
            with pytest.raises(FMICallException, match="status 3"):
                s.doStep(0.0, 1.0)
        s.doStep(0.0, 1e-5)
        runs.append((s.getFloat64 if three else s.getReal)([vrs["F_mesh_1"], vrs["omega_in"]]))
        s.terminate()
        s.freeInstance()
    assert runs[0] == runs[1]
    st = make_stepper(GearTrain(stiffness_ratio_1=1.5), omega0=tuple(1000.0 * u0))
    with pytest.raises(ValueError, match=r"h = 1.0 s: .* need 262144 internal steps .*valid: at most 65536"):
        st.step(1.0, np.zeros(3))
    st.step(1e-5, np.zeros(3))
    assert np.allclose(st.force[0], runs[1][0], rtol=1e-9, atol=0)


@pytest.mark.parametrize("version", VERSIONS)
def test_variable_steps_and_reset(native_dir, version):
    """Communication steps of changing size follow the Python memory solver stepped with the same
    sizes (≤ 1e-12 relative); after reset and a new initialisation the instance repeats the run
    bit for bit; two instances in one process stay independent."""
    three = version == "3.0"
    a, vrs = _slave(native_dir, version, "a")
    other, _ = _slave(native_dir, version, "other")
    set_a, get_a = (a.setFloat64, a.getFloat64) if three else (a.setReal, a.getReal)
    set_o = other.setFloat64 if three else other.setReal
    tau = [vrs["tau_in"], vrs["tau_mid"], vrs["tau_out"]]
    names = ("theta_in", "theta_mid", "theta_out", "omega_in", "omega_mid", "omega_out", "delta_1", "delta_2",
             "F_mesh_1", "F_mesh_2")
    outs = [vrs[k] for k in names]
    steps = [1e-5, 2.5e-6, 3e-5, 1e-5, 7.3e-6, 1e-5, 4e-5] * 6
    torques = [(100.0 + 10 * k, 5.0, -300.0 + k) for k in range(len(steps))]
    set_o(tau, [-50.0, 0.0, 80.0])
    other.exitInitializationMode()

    def run():
        set_a([vrs["alpha_1"], vrs["c_alpha_2"]], [0.35, 4e5])
        set_a(tau, list(torques[0]))
        a.exitInitializationMode()
        t, rows = 0.0, []
        for h, tq in zip(steps, torques):
            set_a(tau, list(tq))
            a.doStep(t, h)
            other.doStep(t, h)       # another instance stepping in between
            t += h
            rows.append(get_a(outs))
        return np.array(rows)

    first = run()
    for s in (a, other):
        s.reset()
        _enter_initialisation(s, three)
    set_o(tau, [-50.0, 0.0, 80.0])
    other.exitInitializationMode()
    assert np.array_equal(run(), first)
    st = make_stepper(GearTrain(alpha_1=0.35, c_alpha_2=4e5), "memory")
    ref = []
    for h, tq in zip(steps, torques):
        st.step(h, np.array(tq))
        ref.append(st.outputs.copy())
    err = rel_errors(first, np.array(ref))
    assert max(err.values()) <= RTOL_PYTHON[1e-6], err
    for s in (a, other):
        s.terminate()
        s.freeInstance()


# =================================================================================================
# numbers: the Python memory solver and the exact solutions
# =================================================================================================
@pytest.fixture(scope="module")
def references():
    return {name: exact_response(GearTrain(**kw)) for name, kw in CASES.items()}


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("tol", sorted(RTOL_PYTHON))
@pytest.mark.parametrize("case", CASES)
def test_agrees_with_python_memory_solver_and_exact(unpacked, host, references, case, tol, version):
    """C host vs fracgear.simulate(..., solver="memory") at the same tolerance, and vs the exact
    solution of tests/exact/ with the Python solver's bound."""
    params = {**CASES[case], "tolerance": tol}
    got = host_outputs(host, *host_args("run", version, binary(unpacked[version], version), token(unpacked[version]),
                                        params=params))[:, 1:]
    train = GearTrain(**CASES[case])
    err = rel_errors(got, python_outputs(train, tol))
    assert max(err.values()) <= RTOL_PYTHON[tol], err
    ref = references[case]
    exact = np.hstack([ref[q] for q in QUANTITIES])[1:]
    err_exact = rel_errors(got, exact)
    assert max(err_exact.values()) <= EXACT_BOUND[tol], err_exact


# =================================================================================================
# the FMU's own sources; valgrind
# =================================================================================================
SIMD_CHECK = r"""
#include <stdio.h>
#include <string.h>
#include "gear_linalg.h"
/* the product on both paths, bit for bit, over sizes around the vector widths and the four-column passes */
int main(void)
{
    static double AT[131 * 129], x[131], ya[129], yb[129];
    unsigned long long r = 88172645463325252ULL;
    const GearSimd simd = gear_simd_detect();   /* the AVX2 path only where the CPU has it */
    int rows, cols, k, bad = 0;
    for (k = 0; k < 131 * 129; k++) {
        r ^= r << 13; r ^= r >> 7; r ^= r << 17;
        AT[k] = (double)(r >> 11) / 9007199254740992.0 - 0.5;
    }
    for (k = 0; k < 131; k++)
        x[k] = AT[k * 7] * 1e3;
    for (rows = 1; rows <= 129; rows += 7)
        for (cols = 1; cols <= 131; cols += 5) {
            for (k = 0; k < rows; k++)
                ya[k] = yb[k] = x[k % 131];
            gear_axpy_matvec(GEAR_SIMD_BASELINE, rows, cols, AT, x, ya);
            gear_axpy_matvec(simd, rows, cols, AT, x, yb);
            bad += memcmp(ya, yb, sizeof(double) * (size_t)rows) != 0;
        }
    printf("%d %d\n", (int)simd, bad);
    return 0;
}
"""


@pytest.mark.skipif(native_build.system_cc() is None, reason="no system C compiler")
def test_the_avx2_product_gives_the_baseline_bits(tmp_path):
    """The propagator product compiled for AVX2 (taken where CPUID has it) sums every entry as the baseline
    build does: the same bits for every size, so the FMU's results do not depend on the CPU."""
    src = tmp_path / "src"
    native_build.stage_sources(src, "2.0")
    (tmp_path / "check.c").write_text(SIMD_CHECK)
    exe = tmp_path / "check"
    proc = subprocess.run([*native_build.system_cc(), *native_build.CFLAGS, "-I", str(src), str(tmp_path / "check.c"),
                           str(src / "gear_linalg.c"), "-o", str(exe), "-lm"], capture_output=True, text=True)
    assert proc.returncode == 0 and not proc.stderr.strip(), proc.stderr
    detected, bad = map(int, subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.split())
    assert bad == 0
    if not re.search(r"\bavx2\b", Path("/proc/cpuinfo").read_text() if Path("/proc/cpuinfo").exists() else ""):
        pytest.skip(f"no AVX2 on this CPU: both products ran the baseline path (detected {detected})")
    assert detected == 1


@pytest.mark.skipif(native_build.system_cc() is None, reason="no system C compiler")
@pytest.mark.parametrize("version", VERSIONS)
def test_compiles_from_its_own_sources(unpacked, host, version, tmp_path):
    """sources/ of the FMU (listed in <SourceFiles> / buildDescription.xml) and the standard FMI
    headers are all it takes: the binary the system cc builds from them (x86-64 without -march has no
    FMA to contract into) gives the shipped binary's results (zig, glibc 2.17) bit for bit, with the
    linear and the nonlinear mesh."""
    src = unpacked[version] / "sources"
    if version == "2.0":
        files = re.findall(r'<File name="([^"]+)"', (unpacked[version] / "modelDescription.xml").read_text())
    else:
        files = re.findall(r'<SourceFile name="([^"]+)"', (src / "buildDescription.xml").read_text())
    assert files and all((src / f).exists() for f in files)
    lib = tmp_path / "rebuilt.so"
    proc = subprocess.run([*native_build.system_cc(), "-std=c99", "-O2", "-fPIC", "-shared", "-isystem",
                           str(FMI_HEADERS), *(str(src / f) for f in files), "-o", str(lib), "-lm"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    tok = token(unpacked[version])
    for params in ({"alpha_1": 0.8, "c_1": 2e9},
                   {"backlash_1": 20e-6, "stiffness_ratio_2": 1.5, "ste_amplitude_1": 1e-6, "omega_in_0": 200.0}):
        args = dict(n=100, params=params)
        a = run_host(host, *host_args("run", version, lib, tok, **args)).stdout
        b = run_host(host, *host_args("run", version, binary(unpacked[version], version), tok, **args)).stdout
        assert a and a == b, params


@pytest.mark.slow   # two valgrind runs of ~60-90 s each: make test-all
@pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind not installed")
@pytest.mark.parametrize("version", VERSIONS)
def test_valgrind_clean(unpacked, host, version):
    """Run, FMU state round trips (linear mesh: the modal form and the matrix-exponential path;
    nonlinear mesh) and an invalid parameter set under valgrind (memcheck): no error, no leak; four
    instances in four threads under helgrind: no data race."""
    lib, tok = binary(unpacked[version], version), token(unpacked[version])
    vg = ["valgrind", "--error-exitcode=99", "--leak-check=full", "--errors-for-leak-kinds=definite,indirect",
          "-q"]
    env = {"PATH": os.environ.get("PATH", "")}
    # the nonlinear mesh with few bisection levels (event_tolerance 1e-7): matrix exponentials are slow
    # under valgrind
    mesh = {"backlash_1": 20e-6, "stiffness_ratio_2": 1.5, "ste_amplitude_1": 1e-6, "omega_in_0": 200.0,
            "event_tolerance": 1e-7}
    for args, rc in ((host_args("run", version, lib, tok, n=20), 0),
                     (host_args("state", version, lib, tok, n=20, params={"alpha_1": 0.2}), 0),
                     (host_args("state", version, lib, tok, n=10, params=mesh), 0),
                     (host_args("state", version, lib, tok, n=10, params=CRITICAL), 0),   # the expm path
                     (host_args("run", version, lib, tok, n=1, params={"alpha_1": 1.5}), 1)):
        proc = subprocess.run([*vg, str(host), *args], capture_output=True, text=True, env=env, timeout=600)
        assert proc.returncode == rc, proc.stderr[-3000:]
        assert "Invalid" not in proc.stderr and "definitely lost" not in proc.stderr, proc.stderr[-3000:]
    proc = subprocess.run(["valgrind", "--tool=helgrind", "--error-exitcode=99", "-q", str(host),
                           *host_args("threads", version, lib, tok, n=20)], capture_output=True, text=True, env=env,
                          timeout=600)
    assert proc.returncode == 0 and proc.stdout.strip() == "identical", proc.stderr[-3000:]


def test_libcosim_runs_the_native_fmu(native_dir):
    """libcosim (FMI 2.0, integer-nanosecond time) steps the native FMU like fracgear.simulate."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave
    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_step_size(step_size=10_000)
    gear = ex.add_local_slave(CosimLocalSlave(fmu_path=str(fmu_path(native_dir, "2.0")), instance_name="gear"))
    vrs = {v.name.decode(): v.reference for v in ex.slave_variables(gear)}
    for name, x in zip(("tau_in", "tau_mid", "tau_out"), TORQUE):
        ex.real_initial_value(gear, vrs[name], float(x))
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    names = ("theta_in", "theta_mid", "theta_out", "omega_in", "omega_mid", "omega_out", "delta_1", "delta_2",
             "F_mesh_1", "F_mesh_2")
    assert ex.step(step_count=N_STEPS)
    got = np.array([obs.last_real_values(gear, [vrs[k] for k in names])])
    ref = python_outputs(GearTrain(), 1e-6)[-1:]
    err = rel_errors(got, ref)
    assert max(err.values()) <= RTOL_PYTHON[1e-6], err


@pytest.mark.parametrize("version", VERSIONS)
def test_initial_state_and_quasi_static_start_as_the_python_solver(native_dir, version):
    """Initial angles and speeds and start_quasi_static (Boolean) through plain simulate_fmu give
    fracgear.simulate(..., theta0, omega0, quasi_static=True), ≤ 1e-12 relative; at t = 0 the
    outputs are the initial values with the relaxed force F = c δ0."""
    theta0, omega0 = (0.3, 0.1, -0.2), (50.0, 35.0, 9.0)
    start = {"alpha_1": 0.6, "c_alpha_1": 1e6, "start_quasi_static": True,
             **dict(zip(("tau_in", "tau_mid", "tau_out"), TORQUE)),
             **{f"theta_{k}_0": x for k, x in zip(("in", "mid", "out"), theta0)},
             **{f"omega_{k}_0": x for k, x in zip(("in", "mid", "out"), omega0)}}
    r = simulate_fmu(str(fmu_path(native_dir, version)), stop_time=N_STEPS * DT, output_interval=DT,
                     start_values=start)
    names = ("theta_in", "theta_mid", "theta_out", "omega_in", "omega_mid", "omega_out", "delta_1", "delta_2",
             "F_mesh_1", "F_mesh_2")
    got = np.column_stack([r[k] for k in names])
    ref = simulate(GearTrain(alpha_1=0.6, c_alpha_1=1e6), N_STEPS * DT, DT, *TORQUE, theta0=theta0, omega0=omega0,
                   quasi_static=True)
    want = np.hstack([ref.theta, ref.omega, ref.delta, ref.force])
    err = rel_errors(got, want)
    assert max(err.values()) <= RTOL_PYTHON[1e-6], err
    train = GearTrain(alpha_1=0.6, c_alpha_1=1e6)
    delta0 = train.mesh_vectors.T @ np.array(theta0) + train.static_deflection(TORQUE)
    assert np.allclose(got[0, 6:8], delta0, rtol=1e-14, atol=0)
    assert np.allclose(got[0, 8:10], train.stiffnesses * delta0, rtol=1e-14, atol=0)
    assert np.array_equal(got[0, 3:6], omega0) and got[0, 0] == theta0[0]


def test_balanced_load_has_no_spurious_rigid_drift(unpacked, host):
    """Balanced torques (u0ᵀτ ≈ 0, the Table 1 load of bench_fmu.py) for 10 s at h = 1e-4 s: the
    rigid acceleration is computed to one rounding (error-free products), so the angles follow the
    Python solver to 1e-10 of their size (a plain dot product drifts by ~3e-6 of it, like t²)."""
    train = GearTrain()
    r = train.base_radii
    tau = (100.0, 0.0, float(-100.0 * (r[1] / r[0]) * (r[3] / r[2])))
    n, h = 100_000, 1e-4
    got = host_outputs(host, *host_args("run", "2.0", binary(unpacked["2.0"], "2.0"), token(unpacked["2.0"]),
                                        n=n, dt=h, tau=tau))[-1, 1:]
    res = simulate(train, n * h, h, *tau)
    want = np.concatenate([res.theta[-1], res.omega[-1], res.delta[-1], res.force[-1]])
    assert np.all(np.abs(got[0:3] - want[0:3]) <= 1e-10 * np.abs(res.theta).max()), (got[0:3], want[0:3])
    assert np.all(np.abs(got[6:10] - want[6:10]) <= 1e-10 * np.abs(want[6:10])), (got[6:10], want[6:10])


@pytest.mark.parametrize("start, library", [
    ({"theta_in_0": 1.0}, dict(theta0=(1.0, 0.0, 0.0))),
    ({"omega_mid_0": -4e4}, dict(omega0=(0.0, -4e4, 0.0))),
    ({"start_quasi_static": True, "tau_out": -1e10}, dict(quasi_static_tau=(0.0, 0.0, -1e10))),
])
def test_initial_state_out_of_range_named_as_the_library_does(native_dir, tmp_path, start, library):
    """Plain `fmpy simulate` fails at initialisation with the library's own message."""
    with pytest.raises(ValueError) as err:
        make_stepper(GearTrain(), "memory", **library)
    values = [str(x).lower() if isinstance(x, bool) else repr(x) for x in start.values()]
    args = [a for pair in zip(start, values) for a in pair]
    proc = subprocess.run([str(Path(sys.executable).parent / "fmpy"), "simulate", str(fmu_path(native_dir, "2.0")),
                           "--start-values", *args], capture_output=True, text=True, cwd=tmp_path)
    text = proc.stdout + proc.stderr
    assert proc.returncode != 0 and f"invalid parameters: {err.value}" in text, (str(err.value), text)


@pytest.mark.slow
def test_bench_native_smoke(tmp_path):
    """benchmarks/bench_native.py in a tiny setting runs and reports all three FMUs in both hosts
    (timings of a smoke run mean nothing)."""
    import json
    proc = subprocess.run([sys.executable, str(HERE.parent / "benchmarks" / "bench_native.py"), "--smoke",
                           "--out", str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    data = json.loads((tmp_path / "native_smoke.json").read_text())
    for host in ("c_host_ns", "fmpy_ns"):
        assert set(data[host]) == {"native", "pythonfmu", "do-nothing"} and all(v > 0 for v in data[host].values())


@pytest.mark.skipif(native_build.system_cc() is None, reason="no system C compiler")
def test_without_zig_the_build_says_so_and_keeps_the_host_binary(tmp_path, monkeypatch):
    """Without ziglang: the host binary from the system cc, with a warning that it needs this
    machine's glibc; every cross platform left out with a warning (an error with require_cross)."""
    monkeypatch.setattr(native_build, "zig_command", lambda: None)
    lines = []
    paths = native_build.build_native(tmp_path / "a", cross=True, log=lines.append)
    warnings = [x for x in lines if x.startswith("WARNING: no ")]
    assert len(warnings) == 2 * len(native_build.CROSS) and all("zig is not available" in x for x in warnings)
    host_warnings = [x for x in lines if x.startswith("WARNING: ") and "not glibc 2.17" in x]
    assert len(host_warnings) == 2 and all("pip install ziglang" in x for x in host_warnings), lines
    for path, folder in zip(paths, (native_build.HOST.fmi2, native_build.HOST.fmi3)):
        with zipfile.ZipFile(path) as z:
            assert sorted({n.split("/")[1] for n in z.namelist() if n.startswith("binaries/")}) == [folder]
    with pytest.raises(native_build.NativeBuildError, match="zig is not available"):
        native_build.build_native(tmp_path / "b", cross=True, require_cross=True, log=lines.append)


def test_without_any_compiler_the_build_names_both(tmp_path, monkeypatch):
    monkeypatch.setattr(native_build, "zig_command", lambda: None)
    monkeypatch.setattr(native_build, "system_cc", lambda: None)
    with pytest.raises(native_build.NativeBuildError, match=r"zig comes with the \[fmu\] extra.*or install cc"):
        native_build.build_native(tmp_path, log=lambda *a: None)
    assert not list(tmp_path.iterdir())


def test_host_build_reports_each_binary(native_build_log):
    """A line when each compile starts and one when it is done; the zig target names the glibc."""
    dest, lines = native_build_log
    for name, folder in ((native_build.FMU_NAMES["2.0"], "linux64"), (native_build.FMU_NAMES["3.0"], "x86_64-linux")):
        what = f"(zig cc -target x86_64-linux-gnu.{native_build.GLIBC})" if ZIG else "("
        assert any(x.startswith(f"native: compiling {name}: {folder} {what}") for x in lines), lines
        assert any(re.fullmatch(rf"native: {name}: {folder} done in [0-9.]+ s", x) for x in lines), lines
        assert f"built {dest / name} (binaries: {folder})" in lines


# =================================================================================================
# the nonlinear mesh: the same numbers as fracgear's ContactStepper
# =================================================================================================
# Measured max relative differences native vs Python over these runs: 2.1e-13 (backlash), 3.7e-14
# (stiffness wave), 1.4e-12 (transmission error), 1.0e-12 (all of them), 4.6e-13 (damping bound): the
# same algorithm, the products rounding differently; the events fall in the same pieces, so the contact
# states are equal.
RTOL_MESH = 1e-9
MESH_GROUPS = {**GROUPS, "mesh_frequency": slice(12, 14), "dynamic_factor": slice(14, 16)}


def _rigid_speed(w):
    """Initial speeds of a rigid spin at pinion speed w (rad/s), as FMU start values and as omega0."""
    u0 = GearTrain().rigid_mode
    return dict(zip(("omega_in_0", "omega_mid_0", "omega_out_0"), (w * u0).tolist()))


def _reversing(t):
    """Drive 50 N·m for 1 ms, then -50 N·m: the pinion's teeth leave the front flank, cross the
    backlash and hit the back flank."""
    return (50.0 if t < 1e-3 else -50.0, 0.0, 0.0)


MESH_CASES = {   # name: (start values, torques of t, steps of DT)
    "backlash, reversing torque": ({"backlash_1": 20e-6}, _reversing, 300),
    "stiffness wave at speed": ({"stiffness_ratio_1": 1.5, **_rigid_speed(300.0)}, lambda t: tuple(TORQUE), 200),
    "transmission error at speed": ({"ste_amplitude_2": 2e-6, **_rigid_speed(100.0)}, lambda t: tuple(TORQUE), 200),
    "everything, coarse settings": ({"backlash_2": 5e-6, "stiffness_ratio_2": 1.3, "mesh_phase_1": 0.4,
                                     "contact_ratio_2": 1.55, "ste_amplitude_2": 2e-6, "ste_third_1": 1e-6,
                                     "alpha_1": 0.3, "steps_per_mesh_cycle": 8, "event_tolerance": 1e-8,
                                     **_rigid_speed(300.0)},
                                    lambda t: (100.0 if t < 5e-4 else -80.0, 0.0, -300.0), 120),
    "linear mesh (defaults)": ({"alpha_2": 0.7}, lambda t: (100.0 + 1e5 * t, 10.0, -300.0), 100),
    # the damping bound on both meshes: mesh 1 a Table 1 dashpot (α = 1, bounded over each approach), mesh 2
    # fractional (bounded for ~1 µs at each contact); the bounded mode on both flanks of both
    "backlash with the damping bound": ({"backlash_1": 20e-6, "backlash_2": 10e-6, "alpha_1": 1.0,
                                         "damping_bound_1": True, "damping_bound_2": True}, _reversing, 300),
}
_SETTINGS = ("event_tolerance", "steps_per_mesh_cycle")


def _python_mesh_run(start: dict, torque, n: int) -> np.ndarray:
    """(n, 16): the 10 outputs and the 6 mesh outputs of fracgear.make_stepper after each step."""
    omega0 = tuple(start.get(k, 0.0) for k in _rigid_speed(0.0))
    train = GearTrain(**{k: v for k, v in start.items() if k not in _SETTINGS and not k.startswith("omega_")})
    st = make_stepper(train, "memory", omega0=omega0, **{k: start[k] for k in _SETTINGS if k in start})
    rows = []
    for k in range(n):
        t = k * DT
        st.step((k + 1) * DT - t, np.array(torque(t)))
        rows.append(st.outputs.tolist() + st.mesh_outputs())
    return np.array(rows)


def _native_mesh_run(native_dir, version: str, start: dict, torque, n: int) -> np.ndarray:
    """The same run through the native FMU with fmpy (contact_i read by getInteger / getInt32)."""
    three = version == "3.0"
    s, vrs = _slave(native_dir, version, "mesh")
    md = read_model_description(str(fmu_path(native_dir, version)))
    kinds = {v.name: v.type for v in md.modelVariables}
    set_real, get_real = (s.setFloat64, s.getFloat64) if three else (s.setReal, s.getReal)
    set_int, get_int = (s.setInt32, s.getInt32) if three else (s.setInteger, s.getInteger)
    for name, x in start.items():
        if kinds[name] == "Boolean":
            s.setBoolean([vrs[name]], [x])
        else:
            (set_real if kinds[name] in ("Real", "Float64") else set_int)([vrs[name]], [x])
    tau = [vrs[k] for k in ("tau_in", "tau_mid", "tau_out")]
    set_real(tau, list(torque(0.0)))
    s.exitInitializationMode()
    reals = [vrs[k] for k in OUTPUT_NAMES + MESH_OUTPUT_NAMES[2:]]
    ints = [vrs[k] for k in MESH_OUTPUT_NAMES[:2]]
    assert kinds["contact_1"] == ("Int32" if three else "Integer")
    rows = []
    for k in range(n):
        t = k * DT
        set_real(tau, list(torque(t)))
        s.doStep(t, (k + 1) * DT - t)
        r = get_real(reals)
        rows.append(r[:10] + list(get_int(ints)) + r[10:])
    s.terminate()
    s.freeInstance()
    return np.array(rows)


@pytest.fixture(scope="module")
def mesh_references() -> dict:
    return {}


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("case", MESH_CASES)
def test_nonlinear_mesh_as_the_python_solver(native_dir, mesh_references, case, version):
    """The native FMU (fmpy, both FMI versions) against fracgear.make_stepper on the same steps:
    ≤ RTOL_MESH of each quantity's largest value, the same contact states (of a two-sided mesh
    where its force is not ~0: there the state is the sign of a rounding)."""
    start, torque, n = MESH_CASES[case]
    if case not in mesh_references:
        mesh_references[case] = _python_mesh_run(start, torque, n)
    ref = mesh_references[case]
    got = _native_mesh_run(native_dir, version, start, torque, n)
    err = {q: float(np.abs(got[:, s] - ref[:, s]).max() / max(np.abs(ref[:, s]).max(), 1e-300))
           for q, s in MESH_GROUPS.items()}
    assert max(err.values()) <= RTOL_MESH, err
    for i in (0, 1):
        contact, force = ref[:, 10 + i], ref[:, 8 + i]
        clear = np.abs(force) > 1e-6 * np.abs(force).max() if f"backlash_{i + 1}" not in start else slice(None)
        assert np.array_equal(got[clear, 10 + i], contact[clear]), (i, got[:, 10 + i], contact)
    if case.startswith("backlash"):
        assert set(got[:, 10]) == {1.0, 0.0, -1.0}
        assert np.all(got[got[:, 10] == 0, 8] == 0.0)     # F_mesh_1 exactly 0 while separated
    train = GearTrain()
    assert np.array_equal(got[:, 12:14], np.abs(got[:, 3:5]) * [train.z_1, train.z_3] / (2 * np.pi))   # z·|ω|/2π
    # dynamic factor F/F_static, F_static = pinv(G)(I − M u0 u0ᵀ/u0ᵀMu0)·τ of the step (rigid acceleration
    # taken out, no stiffness)
    M, u0 = train.mass_matrix, train.rigid_mode
    S = np.linalg.pinv(train.mesh_vectors) @ (np.eye(3) - np.outer(M @ u0, u0) / (u0 @ M @ u0))
    static = np.array([S @ torque(k * DT) for k in range(n)])
    assert np.allclose(got[:, 14:16], got[:, 8:10] / static, rtol=1e-12, atol=0)


@pytest.mark.parametrize("version", VERSIONS)
def test_fmu_state_in_the_bounded_mode_replays_bit_for_bit(native_dir, version):
    """The FMU state saved while mesh 1 is in the damping bound's mode (after 15 steps of the bound case:
    the library's mode there has transmits = 2) restores into a fresh instance with the same parameters
    (serialised and deserialised) and the next 100 steps are bit for bit those of the first instance."""
    three = version == "3.0"
    start, torque, _ = MESH_CASES["backlash with the damping bound"]
    gt = GearTrain(**start)
    st = make_stepper(gt)
    for k in range(15):
        st.step(DT, np.array(torque(k * DT)))
    assert st.mode[0][1] == 2

    def instance(name):
        s, vrs = _slave(native_dir, version, name)
        for key, x in start.items():
            (s.setBoolean if isinstance(x, bool) else s.setFloat64 if three else s.setReal)([vrs[key]], [x])
        (s.setFloat64 if three else s.setReal)([vrs[k] for k in ("tau_in", "tau_mid", "tau_out")], list(torque(0.0)))
        s.exitInitializationMode()
        return s, vrs

    def run(s, vrs, k0, n):
        out = []
        for k in range(k0, k0 + n):
            (s.setFloat64 if three else s.setReal)([vrs[x] for x in ("tau_in", "tau_mid", "tau_out")],
                                                   list(torque(k * DT)))
            s.doStep(k * DT, DT)
            out.append((s.getFloat64 if three else s.getReal)([vrs[x] for x in OUTPUT_NAMES]))
        return out

    a, vrs = instance("a")
    run(a, vrs, 0, 15)
    state = a.getFMUState() if three else a.getFMUstate()
    blob = bytes(a.serializeFMUState(state) if three else a.serializeFMUstate(state))
    first = run(a, vrs, 15, 100)
    b, _ = instance("b")
    restored = b.deserializeFMUState(blob) if three else b.deSerializeFMUstate(blob)
    b.setFMUState(restored) if three else b.setFMUstate(restored)
    assert run(b, vrs, 15, 100) == first
    for s in (a, b):
        s.terminate()
        s.freeInstance()


@pytest.mark.parametrize("version", VERSIONS)
def test_quasi_static_start_with_nonlinear_mesh(native_dir, version):
    """start_quasi_static with a stiffness wave and backlash through plain simulate_fmu: the t = 0
    outputs of fracgear's ContactStepper (δ0 through the loaded flank at the initial stiffness level,
    F(0) = s c g0, dynamic factors 1 to rounding), then the same run (≤ RTOL_MESH)."""
    mesh = {"stiffness_ratio_1": 1.5, "mesh_phase_1": 0.5, "backlash_2": 4e-6}
    tau = dict(zip(("tau_in", "tau_mid", "tau_out"), TORQUE))
    r = simulate_fmu(str(fmu_path(native_dir, version)), stop_time=50 * DT, output_interval=DT,
                     start_values={**mesh, **tau, "start_quasi_static": True})
    got = np.column_stack([r[k] for k in OUTPUT_NAMES + MESH_OUTPUT_NAMES])
    st = make_stepper(GearTrain(**mesh), "memory", quasi_static_tau=TORQUE)
    ref = [st.outputs.tolist() + st.mesh_outputs(TORQUE)]
    for _ in range(50):
        st.step(DT, TORQUE)
        ref.append(st.outputs.tolist() + st.mesh_outputs())
    ref = np.array(ref)
    assert np.allclose(got[0, 14:16], 1.0, rtol=1e-12, atol=0) and np.array_equal(got[0, 10:12], [1, 1])
    err = {q: float(np.abs(got[:, s] - ref[:, s]).max() / np.abs(ref[:, s]).max())
           for q, s in MESH_GROUPS.items()}
    assert max(err.values()) <= RTOL_MESH, err


def test_fmpy_simulate_with_backlash(native_dir, tmp_path):
    """Plain `fmpy simulate` with backlash_1: runs, contact_1 in the result, F_mesh_1 = 0 where
    contact_1 = 0."""
    out = tmp_path / "out.csv"
    proc = subprocess.run([str(Path(sys.executable).parent / "fmpy"), "simulate", str(fmu_path(native_dir, "2.0")),
                           "--start-values", "backlash_1", "20e-6", "tau_in", "50", "--output-file", str(out)],
                          capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    r = np.genfromtxt(out, delimiter=",", names=True)
    assert set(r["contact_1"]) == {0.0, 1.0} and np.all(r["F_mesh_1"][r["contact_1"] == 0] == 0.0)
    assert r["F_mesh_1"].max() > 0


@pytest.mark.parametrize("version", VERSIONS)
def test_fmu_state_replay_with_nonlinear_mesh(unpacked, host, version):
    """The FMU state holds the mode and the new slots: restored into a fresh instance (default
    parameters: the system is rebuilt), the replay is bit-identical (C host); four instances in
    four threads as one by one."""
    lib, tok = binary(unpacked[version], version), token(unpacked[version])
    params = {"backlash_1": 20e-6, "stiffness_ratio_2": 1.5, "ste_amplitude_1": 1e-6, "omega_in_0": 200.0}
    proc = run_host(host, *host_args("state", version, lib, tok, n=300, params=params))
    assert proc.stdout.startswith("identical"), proc.stdout
    proc = run_host(host, *host_args("threads", version, lib, tok, n=100, params=params))
    assert proc.stdout.strip() == "identical", proc.stdout


# =================================================================================================
# the linear stepper's modal form: the eigendecomposition in C, the decision, the agreement
# =================================================================================================
# Critical damping of the α = 1 train's upper mode at cα_1 = cα_2 = 104457.1034959191 N·s/m (found
# by bisection on numpy's count of real eigenvalues): the balanced eigenvectors' condition number is
# 1.4e8 there (the matrix-exponential path), 5.5e4 at 104457.103391462 (still the modal form).
CRITICAL = {"alpha_1": 1.0, "alpha_2": 1.0, "c_alpha_1": 104457.1034959191, "c_alpha_2": 104457.1034959191}
NEAR_CRITICAL = {**CRITICAL, "c_alpha_1": 104457.103391462, "c_alpha_2": 104457.103391462}
EIGEN_CASES = {   # name: (train parameters, tolerance)
    "table1": ({}, 1e-6),
    "table1 at 1e-9": ({}, 1e-9),
    "elastic": ({"alpha_1": 0.0, "alpha_2": 0.0}, 1e-6),
    "viscous": ({"alpha_1": 1.0, "alpha_2": 1.0}, 1e-6),
    "alpha near 0": ({"alpha_1": 1e-9}, 1e-6),
    "alpha near 1": ({"alpha_2": 1.0 - 4e-9}, 1e-6),
    "mixed 0.02/0.98 at 1e-9": ({"alpha_1": 0.02, "alpha_2": 0.98}, 1e-9),
    "near critical damping": (NEAR_CRITICAL, 1e-6),
}


@pytest.fixture(scope="session")
def linalg_host(unpacked, tmp_path_factory) -> Path:
    """tests/native_host.c with its eigen mode: compiled with -DNATIVE_HOST_LINALG and the FMU's own
    sources/gear_linalg.c (the bottom layer of the model on its own), the build's floating-point flags."""
    src = unpacked["2.0"] / "sources"
    exe = tmp_path_factory.mktemp("linalg") / "native_host_linalg"
    proc = subprocess.run([*CC, "-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror", "-O2", "-ffp-contract=off",
                           "-isystem", str(FMI_HEADERS), "-DNATIVE_HOST_LINALG", "-I", str(src),
                           str(HERE / "native_host.c"), str(src / "gear_linalg.c"), "-ldl", "-pthread", "-lm",
                           "-o", str(exe)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return exe


def c_eigen(exe: Path, A: np.ndarray) -> dict:
    """The native_host eigen mode on A: D, the eigenvalues, the complex eigenvectors, the condition
    number and the balanced matrix."""
    n = len(A)
    text = f"{n}\n" + "\n".join(" ".join(repr(float(x)) for x in row) for row in A) + "\n"
    proc = subprocess.run([str(exe), "eigen"], input=text, capture_output=True, text=True, env={}, timeout=600)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    head = {line.split()[0]: np.array(line.split()[1:], dtype=float) for line in lines[:4]}
    wr, wi = head["wr"], head["wi"]
    V = np.loadtxt(lines[4:4 + n], ndmin=2)
    Vc = V.astype(complex)
    j = 0
    while j < n:   # a pair: the columns j, j + 1 are the real and imaginary parts of the first member
        if wi[j] != 0.0:
            assert wi[j] > 0.0 and wi[j + 1] == -wi[j] and wr[j + 1] == wr[j], (j, wr[j:j + 2], wi[j:j + 2])
            Vc[:, j], Vc[:, j + 1] = V[:, j] + 1j * V[:, j + 1], V[:, j] - 1j * V[:, j + 1]
            j += 2
        else:
            j += 1
    return {"d": head["d"], "lam": wr + 1j * wi, "V": Vc, "cond": float(head["cond"][0]),
            "Ab": np.loadtxt(lines[4 + n:4 + 2 * n], ndmin=2)}


def _matching(lam: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """The indices into lam that pair each of ref's eigenvalues with its nearest (an assignment)."""
    from scipy.optimize import linear_sum_assignment
    rows, cols = linear_sum_assignment(np.abs(lam[:, None] - ref[None, :]))
    out = np.empty(len(ref), dtype=int)
    out[cols] = rows
    return out


def _condition_numbers(V: np.ndarray) -> np.ndarray:
    """Each eigenvalue's condition number |w_i| |v_i| (w_i: the rows of V^-1)."""
    return np.linalg.norm(np.linalg.inv(V), axis=1) * np.linalg.norm(V, axis=0)


@pytest.mark.parametrize("case", EIGEN_CASES)
def test_eigendecomposition_of_the_generator_as_numpy(linalg_host, case):
    """gear_linalg.c on the elastic generator A = Aug[:ne, :ne] of fracgear's MemoryStepper: the
    balancing D and the balanced matrix Ab are scipy's matrix_balance(permute=False) bit for bit;
    the eigenpairs reconstruct Ab, ||Ab V − V Λ||_1 ≤ 1e-15 ||Ab||_1 (measured ≤ 2e-16, numpy's
    3e-15); every eigenvalue is within 1e-14 ||Ab||_1 κ_i of numpy's (κ_i its condition number;
    measured ≤ 2.7e-15: numpy's backward error; the two slow kernel modes of equal rates differ by up
    to 5e-4 relatively, see the next test for who is right); the eigenvectors have unit norm; the
    1-norm condition number is within 2% of the library's modal_condition (measured ≤ 0.5%: the
    bases of clusters of equal eigenvalues differ) and on the same side of MODAL_CONDITION_LIMIT."""
    import scipy.linalg

    from fracgear.solvers.memory import MemoryStepper
    kw, tol = EIGEN_CASES[case]
    st = MemoryStepper(GearTrain(**kw), tolerance=tol)
    A = st.aug[:st.ne, :st.ne]
    got = c_eigen(linalg_host, A)
    Ab, (scale, _) = scipy.linalg.matrix_balance(A, permute=False, separate=True)
    assert np.array_equal(got["d"], scale) and np.array_equal(got["Ab"], Ab)
    lam, V, norm = got["lam"], got["V"], np.linalg.norm(Ab, 1)
    assert np.linalg.norm(Ab @ V - V * lam, 1) <= 1e-15 * norm
    assert np.allclose(np.linalg.norm(V, axis=0), 1.0, rtol=0, atol=1e-14)
    ref = np.linalg.eigvals(Ab)
    k = _matching(lam, ref)
    dev = np.abs(lam[k] - ref) / (norm * _condition_numbers(V)[k])
    assert dev.max() <= 1e-14, dev.max()
    assert got["cond"] == pytest.approx(st.modal_condition, rel=0.02)
    assert (got["cond"] <= MemoryStepper.MODAL_CONDITION_LIMIT) == st.modal


@pytest.mark.parametrize("kw", [{}, {"alpha_1": 0.02, "alpha_2": 0.98}])
def test_eigenvalues_to_full_precision(linalg_host, kw):
    """Against 30-digit eigenvalues (mpmath) of a small generator (tolerance 1e-2: ne = 48, rates
    from 1e-6 to 1e7 rad/s, Table 1's pairs of equal rates): every eigenvalue of gear_linalg.c within
    1e-13 of its size (measured ≤ 1e-14, after the two Newton steps of gear_linear.c; numpy's QR
    alone: 5e-4, from errors of ~eps |Ab| in the slow ones)."""
    import mpmath
    import scipy.linalg

    from fracgear.solvers.memory import MemoryStepper
    st = MemoryStepper(GearTrain(**kw), tolerance=1e-2)
    A = st.aug[:st.ne, :st.ne]
    Ab = scipy.linalg.matrix_balance(A, permute=False)[0]
    with mpmath.workdps(30):
        exact = np.array([complex(x) for x in mpmath.eig(mpmath.matrix(Ab.tolist()), left=False, right=False)])
    lam = c_eigen(linalg_host, A)["lam"]
    lam = lam[_matching(lam, exact)]
    assert np.abs(exact).min() < 1e-12 * np.linalg.norm(Ab, 1)   # graded: the slow modes are tiny
    assert np.all(np.abs(lam - exact) <= 1e-13 * np.abs(exact)), (np.abs(lam - exact) / np.abs(exact)).max()


@pytest.mark.parametrize("n, seed", [(7, 1), (40, 2), (120, 3)])
def test_eigendecomposition_of_random_matrices(linalg_host, n, seed):
    """Dense random nonsymmetric matrices (complex pairs, no structure): the reconstruction
    ||A V − V Λ||_1 ≤ 1e-14 ||A||_1 and every eigenvalue within 1e-12 ||A||_1 of numpy's; a
    triangular one (every eigenvalue isolated by the Hessenberg form already): its diagonal to 1e-15
    relative."""
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n)) * np.exp(rng.uniform(-3.0, 3.0, n))[None, :]
    got = c_eigen(linalg_host, A)
    Ab, lam, V = got["Ab"], got["lam"], got["V"]
    norm = np.linalg.norm(Ab, 1)
    assert np.any(lam.imag != 0) and np.linalg.norm(Ab @ V - V * lam, 1) <= 1e-14 * norm
    ref = np.linalg.eigvals(A)
    assert np.abs(lam[_matching(lam, ref)] - ref).max() <= 1e-12 * norm
    T = np.triu(A) + np.diag(np.arange(1.0, n + 1))
    lam = c_eigen(linalg_host, T)["lam"]
    assert np.all(lam.imag == 0)
    assert np.allclose(np.sort(lam.real), np.sort(np.diag(T)), rtol=1e-15, atol=0)


def _stepped_runs(native_dir, version, start: dict, steps, torques) -> tuple[np.ndarray, np.ndarray]:
    """The native FMU (fmpy) and fracgear's MemoryStepper over the same steps and torques: (n, 10) each."""
    three = version == "3.0"
    s, vrs = _slave(native_dir, version, "linear")
    set_real, get_real = (s.setFloat64, s.getFloat64) if three else (s.setReal, s.getReal)
    set_real([vrs[k] for k in start], [float(x) for x in start.values()])
    tau = [vrs[k] for k in ("tau_in", "tau_mid", "tau_out")]
    set_real(tau, list(torques[0]))
    s.exitInitializationMode()
    outs = [vrs[k] for k in OUTPUT_NAMES]
    t, got = 0.0, []
    for h, tq in zip(steps, torques):
        set_real(tau, list(tq))
        s.doStep(t, h)
        t += h
        got.append(get_real(outs))
    s.terminate()
    s.freeInstance()
    omega0 = tuple(start.get(k, 0.0) for k in ("omega_in_0", "omega_mid_0", "omega_out_0"))
    train = GearTrain(**{k: v for k, v in start.items() if not k.startswith("omega_") and k != "tolerance"})
    st = make_stepper(train, "memory", tolerance=start.get("tolerance", 1e-6), omega0=omega0)
    ref = []
    for h, tq in zip(steps, torques):
        st.step(h, np.array(tq))
        ref.append(st.outputs.copy())
    return np.array(got), np.array(ref)


LINEAR_CASES = {
    "alpha near 0": {"alpha_1": 1e-9, "alpha_2": 2e-100},
    "alpha near 1": {"alpha_1": 1.0 - 4e-9, "alpha_2": 1.0 - 1e-9},
    "rigid spin": {**_rigid_speed(1000.0), "alpha_2": 0.3},
    "near critical damping": NEAR_CRITICAL,
    "critical damping (matrix-exponential path)": CRITICAL,
}


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("case", LINEAR_CASES)
def test_linear_mesh_with_a_new_step_size_every_step(native_dir, case, version):
    """200 steps of 200 different sizes (5 to 15 us, more than the step-size caches hold) with
    torques changing every step: the native FMU (fmpy) follows fracgear's MemoryStepper stepped the
    same way to RTOL_PYTHON; orders at and near 0 and 1, a rigid spin at 1000 rad/s, a mode close
    to critical damping (modal form, condition number 5.5e4) and at it (the matrix-exponential path
    of both). Measured: at most 5e-13 (α near 0), 2.6e-13 (the spin), 2e-15 (near and at critical
    damping)."""
    n = 200
    steps = [1e-5 * (1.0 + 0.5 * np.sin(1.3 * k)) for k in range(n)]
    torques = [(100.0 + 40.0 * np.sin(0.7 * k), 10.0 * np.cos(0.3 * k), -300.0) for k in range(n)]
    got, ref = _stepped_runs(native_dir, version, LINEAR_CASES[case], steps, torques)
    err = rel_errors(got, ref)
    assert max(err.values()) <= RTOL_PYTHON[1e-6], err


@pytest.mark.parametrize("version", VERSIONS)
def test_modal_form_and_its_fallback_state_and_replay(unpacked, host, version):
    """The modal decision as the library's: at critical damping (condition number 1.4e8) the native
    stepper, as MemoryStepper, takes the matrix-exponential path, whose FMU state holds s (ne + 5),
    theta_r, omega_r against the modal form's z (ne), theta_r, omega_r, delta0 (2): 3 doubles more in
    a blob of the same variables; the replay after a restore is bit-identical on both paths."""
    from fracgear.solvers.memory import MemoryStepper
    assert not MemoryStepper(GearTrain(**CRITICAL)).modal and MemoryStepper(GearTrain(**NEAR_CRITICAL)).modal
    lib, tok = binary(unpacked[version], version), token(unpacked[version])
    sizes = {}
    for name, params in (("modal", NEAR_CRITICAL), ("expm", CRITICAL)):
        proc = run_host(host, *host_args("state", version, lib, tok, n=100, params=params))
        assert proc.stdout.startswith("identical"), proc.stdout
        sizes[name] = int(proc.stdout.split()[1])
    assert sizes["expm"] - sizes["modal"] == 3 * 8, sizes
