"""The native FMUs' heap under the FMI call sequences that free a stepped system: fmi2/fmi3FreeInstance,
Reset and a SetFMUState that replaces the system, each after an odd and an even number of steps,
and the contract's invalid-input sequence (tests/test_fmi_contract.py, case nan_input), through the C
host tests/fmi_host.c under valgrind (memcheck): no invalid read, write or free, no leak.

The modal step of the linear mesh swaps the two halves of one allocation (the modal state and its
scratch), so after an odd number of steps the state pointer is the second half; a free of that
pointer instead of the allocation's is an invalid free that glibc turns into a crash at some later
call or not at all, depending on what the heap held before (in one pytest process: after other
instances). Under valgrind it is reported at the free itself, every time.
"""
from __future__ import annotations

import math
import os
import shutil
import subprocess
import zipfile
from pathlib import Path

import pytest
from conftest import NATIVE_FILES, built_fmu
from fmpy import read_model_description

from fracgear.tooling import native_build

HERE = Path(__file__).resolve().parent
H = 1e-5                                     # s, the communication step
VALGRIND = ["valgrind", "--error-exitcode=99", "--leak-check=full", "--errors-for-leak-kinds=definite,indirect",
            "-q"]
OK, ERROR = 0, 3

pytestmark = pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind not installed")


@pytest.fixture(scope="module")
def heap_host(tmp_path_factory) -> Path:
    """tests/fmi_host.c compiled with the system cc (or zig's) and the FMI headers fmpy ships."""
    cc = native_build.system_cc() or ([*native_build.zig_command(), "cc"] if native_build.zig_command() else None)
    if cc is None:
        pytest.skip("no C compiler")
    exe = tmp_path_factory.mktemp("heap_host") / "fmi_host"
    proc = subprocess.run([*cc, "-std=c99", "-O1", "-g", "-isystem", str(native_build.fmi_headers()),
                           str(HERE / "fmi_host.c"), "-ldl", "-o", str(exe)], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    return exe


def script(md) -> tuple[str, list[int]]:
    """The calls (one per line, fmi_host's commands) and the status each must return."""
    vr = {v.name: v.valueReference for v in md.modelVariables}
    calls: list[tuple[str, int]] = []

    def add(*lines, status=OK):
        calls.extend((line, status) for line in lines)

    def start(**params):
        add("instantiate heap 1", "enter", *(f"set real {vr[k]} {x!r}" for k, x in params.items()), "exit")

    def steps(n):
        add(*[f"step {H!r}"] * n)

    for n in (1, 2, 3):                                  # free after n steps
        start()
        steps(n)
        add("terminate", "free")
    # the contract's nan_input case: 3 steps, state, a refused input, restore, 1 step, refused again,
    # a good input, 1 step (5 steps taken), free with the state freed first
    start()
    steps(3)
    add("getstate", f"set real {vr['tau_in']} {math.nan!r}")
    add(f"step {H!r}", status=ERROR)
    add("setstate")
    steps(1)
    add(f"set real {vr['tau_in']} {math.nan!r}")
    add(f"step {H!r}", status=ERROR)
    add(f"set real {vr['tau_in']} 0.0")
    steps(1)
    add("get real " + " ".join(str(vr[k]) for k in ("theta_in", "omega_in", "F_mesh_1")))
    add("terminate", "freestate", "free")
    # reset after 1 step (the system freed by reset), then a state of another parameter set restored
    # into an instance stepped once: its system is rebuilt and the stepped one freed
    start(alpha_1=0.3)
    steps(1)
    add("getstate", "reset", "enter", "exit")           # the same instance, default parameters
    steps(1)
    add("setstate")
    steps(1)
    add("terminate", "freestate", "free")
    return "".join(line + "\n" for line, _ in calls), [s for _, s in calls]


@pytest.mark.parametrize("name", sorted(NATIVE_FILES.values()))
def test_free_after_steps_under_valgrind(fmu_dir, heap_host, tmp_path, name):
    """Every call of the script returns its status, and memcheck finds no error and no leak."""
    path = built_fmu(fmu_dir, name)
    folder = tmp_path / "fmu"
    with zipfile.ZipFile(path) as z:
        z.extractall(folder)
    md = read_model_description(str(folder))
    version = md.fmiVersion[0]
    platform = native_build.HOST.fmi2 if version == "2" else native_build.HOST.fmi3
    lib = folder / "binaries" / platform / (md.coSimulation.modelIdentifier + native_build.HOST.suffix)
    text, expected = script(md)
    env = {"PATH": os.environ.get("PATH", ""),
           "FMI_HOST_TOKEN": md.guid if version == "2" else md.instantiationToken}
    proc = subprocess.run([*VALGRIND, str(heap_host), version, str(lib)], input=text, capture_output=True,
                          text=True, env=env, timeout=600)
    report = proc.stderr[-4000:]
    assert proc.returncode == 0, f"exit {proc.returncode}\n{report}"
    assert "Invalid" not in proc.stderr and "definitely lost" not in proc.stderr, report
    statuses = [int(line.split()[2]) for line in proc.stdout.splitlines() if line.startswith("= ")]
    assert statuses == expected, proc.stdout[-3000:]
