"""Cross-compiled binaries of the native FMUs (zig from the ziglang package, `build_native(cross=True)`,
the compilers in parallel): every platform folder of FMI 2.0 and FMI 3.0 holds a binary of the right
format and CPU, each compile reported when it starts and ends; both Linux binaries (x86_64, aarch64)
need no glibc symbol version above 2.17 and take their math from the C library; the aarch64 Linux
binary, run under qemu-user (when installed, with the Debian package libc6-arm64-cross) by the test
host cross-compiled the same way, gives the x86_64 results bit for bit (-ffp-contract=off: clang
would contract into aarch64's FMA; glibc's libm has the same algorithms on both); the win64 binary
under wine64 (Debian package wine64, when installed) agrees to 1e-15 relative (its exp, log, log2,
sin and cos are not imported from the UCRT but linked in by zig, and round a few results differently
in the last bit)."""
from __future__ import annotations

import os
import shutil
import struct
import subprocess
import zipfile
from pathlib import Path

import pytest
from test_native_fmu import FMI_HEADERS, HERE, build_host, check_linux_binary, host_args, run_host, token

from fracgear.tooling import native_build

pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(native_build.zig_command() is None, reason="ziglang not installed")]
ARM_SYSROOT = Path("/usr/aarch64-linux-gnu")
WINE = shutil.which("wine64") or next((w for w in ("/usr/lib/wine/wine64",) if os.path.exists(w)), None)
CASE = {"alpha_1": 0.3, "alpha_2": 0.8, "c_alpha_2": 4e5}
# the nonlinear mesh (gear_contact.c, gear_mesh.c: events, sin/cos of the transmission error, log2 of the levels)
MESH_CASE = {"backlash_1": 20e-6, "stiffness_ratio_2": 1.5, "ste_amplitude_1": 1e-6, "omega_in_0": 200.0}


def _kind(data: bytes) -> str:
    """Format and CPU of a binary from its header."""
    if data[:4] == b"\x7fELF":
        machine = struct.unpack_from("<H", data, 18)[0]
        return {0x3E: "elf-x86_64", 0xB7: "elf-aarch64"}.get(machine, f"elf-{machine:#x}")
    if data[:2] == b"MZ":
        pe = struct.unpack_from("<I", data, 0x3C)[0]
        machine = struct.unpack_from("<H", data, pe + 4)[0]
        return {0x8664: "pe-x86_64"}.get(machine, f"pe-{machine:#x}")
    if data[:4] == b"\xcf\xfa\xed\xfe":
        cpu = struct.unpack_from("<I", data, 4)[0]
        return {0x01000007: "macho-x86_64", 0x0100000C: "macho-arm64"}.get(cpu, f"macho-{cpu:#x}")
    return "unknown"


EXPECTED = {"linux64": "elf-x86_64", "x86_64-linux": "elf-x86_64", "aarch64-linux": "elf-aarch64",
            "win64": "pe-x86_64", "x86_64-windows": "pe-x86_64", "darwin64": "macho-x86_64",
            "x86_64-darwin": "macho-x86_64", "aarch64-darwin": "macho-arm64"}


@pytest.fixture(scope="module")
def host(tmp_path_factory) -> Path:
    """The C host for this machine (x86-64 Linux), the reference of the cross-compiled binaries."""
    return build_host(tmp_path_factory.mktemp("host") / "native_host")


def _cross_host(target: str, exe: Path) -> Path:
    """tests/native_host.c cross-compiled with zig for `target`."""
    libs = [] if "windows" in target else ["-ldl", "-pthread"]
    proc = subprocess.run([*native_build.zig_command(), "cc", "-target", target, "-std=c99", "-O2", "-isystem",
                           str(FMI_HEADERS), str(HERE / "native_host.c"), *libs, "-o", str(exe)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return exe


def _unpack(cross_dir: Path, dest: Path) -> tuple[Path, str]:
    """The FMI 2.0 FMU unzipped into dest, and its GUID."""
    with zipfile.ZipFile(cross_dir / native_build.FMU_NAMES["2.0"]) as z:
        z.extractall(dest)
    return dest, token(dest)


@pytest.fixture(scope="module")
def cross_build(tmp_path_factory) -> tuple[Path, list[str]]:
    """The folder of the two FMUs with all platforms, and the lines the build logged."""
    dest, lines = tmp_path_factory.mktemp("native_cross"), []
    native_build.build_native(dest, cross=True, require_cross=True, log=lines.append)
    return dest, lines


@pytest.fixture(scope="module")
def cross_dir(cross_build) -> Path:
    return cross_build[0]


@pytest.mark.parametrize("version", ("2.0", "3.0"))
def test_all_platforms_in_the_fmu(cross_dir, version):
    with zipfile.ZipFile(cross_dir / native_build.FMU_NAMES[version]) as z:
        found = {n.split("/")[1]: _kind(z.read(n)) for n in z.namelist()
                 if n.startswith("binaries/") and not n.endswith("/")}
    platforms = [native_build.HOST, *native_build.CROSS]
    folders = [p.fmi2 if version == "2.0" else p.fmi3 for p in platforms]
    assert sorted(found) == sorted(folders)
    assert found == {f: EXPECTED[f] for f in folders}


def test_each_compile_reported(cross_build):
    _, lines = cross_build
    for version, name in native_build.FMU_NAMES.items():
        for p in (native_build.HOST, *native_build.CROSS):
            label = f"{name}: {p.fmi2 if version == '2.0' else p.fmi3}"
            assert f"native: compiling {label} (zig cc -target {p.zig}) ..." in lines, lines
            assert sum(x.startswith(f"native: {label} done in ") for x in lines) == 1, lines
    assert not [x for x in lines if x.startswith("WARNING")]


@pytest.mark.parametrize("folder", ("linux64", "aarch64-linux"))
@pytest.mark.parametrize("version", ("2.0", "3.0"))
def test_linux_binaries_need_glibc_2_17_and_its_libm(cross_dir, tmp_path, version, folder):
    if version == "3.0":
        folder = {"linux64": "x86_64-linux"}.get(folder, folder)
    name = f"binaries/{folder}/{native_build.MODEL_IDENTIFIER}.so"
    with zipfile.ZipFile(cross_dir / native_build.FMU_NAMES[version]) as z:
        lib = Path(z.extract(name, tmp_path))
    check_linux_binary(lib)


@pytest.mark.skipif(shutil.which("qemu-aarch64") is None or not (ARM_SYSROOT / "lib").is_dir(),
                    reason="qemu-user and libc6-arm64-cross not installed")
@pytest.mark.parametrize("params", [CASE, MESH_CASE], ids=["linear mesh", "nonlinear mesh"])
def test_aarch64_binary_under_qemu_is_bit_identical(cross_dir, host, tmp_path, params):
    arm_host = _cross_host("aarch64-linux-gnu", tmp_path / "native_host_aarch64")
    unpacked, tok = _unpack(cross_dir, tmp_path / "fmu")
    lib = "binaries/{}/GearTransmissionNative.so"
    arm = run_host(arm_host, *host_args("run", "2.0", unpacked / lib.format("aarch64-linux"), tok, n=150,
                                        params=params), wrapper=("qemu-aarch64", "-L", str(ARM_SYSROOT))).stdout
    x86 = run_host(host, *host_args("run", "2.0", unpacked / lib.format("linux64"), tok, n=150, params=params)).stdout
    assert arm and arm == x86


@pytest.mark.skipif(WINE is None, reason="wine64 not installed")
def test_win64_binary_under_wine(cross_dir, host, tmp_path):
    import numpy as np
    exe = _cross_host("x86_64-windows-gnu", tmp_path / "native_host.exe")
    unpacked, tok = _unpack(cross_dir, tmp_path / "fmu")
    args = host_args("run", "2.0", unpacked / "binaries" / "win64" / "GearTransmissionNative.dll", tok, n=150,
                     params=CASE)
    proc = subprocess.run([WINE, str(exe), *args], capture_output=True, text=True, timeout=600,
                          env={"WINEDEBUG": "-all", "WINEPREFIX": str(tmp_path / "wineprefix"),
                               "HOME": str(tmp_path), "PATH": os.environ.get("PATH", "")})
    assert proc.returncode == 0, proc.stderr
    win = np.loadtxt(proc.stdout.replace("\r", "").splitlines(), delimiter=",")
    linux64 = unpacked / "binaries" / "linux64" / "GearTransmissionNative.so"
    x86 = np.loadtxt(run_host(host, *host_args("run", "2.0", linux64, tok, n=150, params=CASE)).stdout.splitlines(),
                     delimiter=",")
    assert win.shape == x86.shape == (150, 11)
    assert np.all(np.abs(win - x86).max(axis=0) <= 1e-15 * np.abs(x86).max(axis=0)), np.abs(win - x86).max(axis=0)
