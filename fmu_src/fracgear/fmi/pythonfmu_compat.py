"""Workarounds for pythonfmu's binaries: the exit abort (Linux), and a slave whose packages are missing.

**A package missing in the importer's Python.** A slave script imports pythonfmu, numpy, scipy, ...
in the Python of the importing process. When one is missing, pythonfmu3's binary crashes (it goes
on with the failed import: a segfault) and pythonfmu's reports only a failed instantiation. A slave
script therefore catches the ImportError and takes the stand-ins of :func:`missing_runtime`: the
module imports, the binary finds the slave class, and instantiating it fails with a message that
names the package and the command that installs the FMU's requirements, on stderr and through the
binary to the importer's logger.

**The exit abort.** pythonfmu 0.7.0 (also as build_fmu.py builds it, fmu_src/pythonfmu_export) and
pythonfmu3 0.3.x ship one binary (``binaries/<platform>/<model>.so``) that holds
its interpreter guard in a global ``std::shared_ptr<PyState>`` and also resets that pointer from an
ELF destructor, ``finalizePythonInterpreter``. The library is marked NODELETE (it has STB_GNU_UNIQUE
symbols), so both run at ``exit()``: first the shared_ptr's static destructor (an ``__cxa_atexit``
handler), which frees the 144-byte control block, then ``_dl_fini`` calls the ELF destructor, which
decrements the use count inside that freed block. When the block lies in glibc's unsorted bin the
decrement corrupts its list link and a later ``free()`` aborts the process ("free(): corrupted
unsorted chunks", status 134) after the simulation has finished.

Calling ``finalizePythonInterpreter`` from a Python ``atexit`` handler, i.e. while the interpreter
finalises and before ``exit()``, releases the guard while it is valid and leaves an empty shared_ptr,
which both later destructors skip. Details: docs/reliability.md.
"""
from __future__ import annotations

import atexit
import ctypes
import os
import sys
from pathlib import Path

_registered: set[str] = set()


def missing_runtime(error: ImportError, base: str) -> tuple:
    """Stand-ins for (Slave, `base`, spec, binding) of a slave script whose imports raised `error`.

    The slave class built on them fails at instantiation with :func:`missing_runtime_message`,
    written to stderr and raised (the binary passes it to the importer's logger, and instantiate
    returns no instance); `base` names the stand-in of pythonfmu's base class ("Fmi2Slave",
    "Fmi3Slave"), by which the binary finds the slave class.
    """
    class MissingRuntime:
        def __init__(self, **kwargs):
            message = missing_runtime_message(type(self).__name__, error, kwargs.get("resources"))
            print(message, file=sys.stderr, flush=True)
            raise ModuleNotFoundError(message, name=error.name) from error

    return MissingRuntime, type(base, (), {"__module__": __name__}), None, None


def missing_runtime_message(model: str, error: ImportError, resources: str | None) -> str:
    """What `model` says when it cannot import a package: which one, in which Python, and the pip
    command that installs the FMU's runtime requirements (resources/requirements.txt)."""
    package = (error.name or "").split(".")[0]
    what = f"the Python package {package!r}" if package else "a Python package it needs"
    requirements = Path(resources or "<the FMU's resources folder>") / "requirements.txt"
    try:        # the file's lines too: an importer may delete the folder when the FMU is done
        listed = [r for r in requirements.read_text(encoding="utf-8").split() if not r.startswith("#")]
    except OSError:
        listed = []
    return (f"{model} cannot run: {what} is missing in the Python that runs this FMU ({sys.executable}): "
            f"{type(error).__name__}: {error}. Install the FMU's runtime requirements into that Python: "
            f"pip install -r {requirements}" + (f" ({' '.join(listed)})" if listed else ""))


def release_interpreter_guard_at_exit(resources: str | None) -> None:
    """Register, once per loaded binary, a call of its ``finalizePythonInterpreter`` at interpreter exit.

    `resources` is the FMU's resources folder (pythonfmu's ``resources`` argument); the binary is
    looked up in the sibling ``binaries/*/`` folders and only attached to if this process has
    already loaded it (RTLD_NOLOAD), so nothing is loaded twice. A no-op off Linux, where the DLL's
    destructors run in a safe order.
    """
    if not sys.platform.startswith("linux") or not resources:
        return
    for so in sorted((Path(resources).parent / "binaries").glob("*/*.so")):
        path = str(so.resolve())
        if path in _registered:
            continue
        try:
            lib = ctypes.CDLL(path, mode=os.RTLD_NOLOAD | os.RTLD_LAZY)
        except OSError:  # a binary of this FMU that this process has not loaded
            continue
        finalize = getattr(lib, "finalizePythonInterpreter", None)
        if finalize is not None:
            finalize.restype = None
            finalize.argtypes = []
            _registered.add(path)
            atexit.register(finalize)
