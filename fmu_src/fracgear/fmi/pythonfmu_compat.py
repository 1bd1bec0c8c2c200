"""Keep pythonfmu's binary from corrupting the heap at process exit (Linux).

pythonfmu 0.7.0 and pythonfmu3 0.3.x ship one binary (``binaries/<platform>/<model>.so``) that holds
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
