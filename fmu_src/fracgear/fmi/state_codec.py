"""Exact, pickle-free serialisation of FMU states: a JSON structure plus the raw bytes of numpy arrays.

An FMU state is a tree of dict/list/tuple/str/bool/int/float/None/complex/numpy arrays (the
slave's values and the stepper's state); :func:`state_to_bytes` writes it so that
:func:`state_from_bytes` gives back every array bit for bit, without pickle (a serialised state
may come from anywhere: reading it must not run code). The ``fmu_`` variants never raise, as
pythonfmu needs: a failure becomes an "invalid" state that restoring then reports.
"""
from __future__ import annotations

import json
import struct
from typing import Any

import numpy as np

_MAGIC = b"FRACGEAR-FMU-STATE\x00"


def state_to_bytes(state: Any) -> bytes:
    """Serialise a state made of dict/list/tuple/str/bool/int/float/None/complex/numpy arrays."""
    blobs: list[bytes] = []
    offset = [0]

    def enc(x):
        if x is None or isinstance(x, (bool, str)):
            return x
        if isinstance(x, float):        # includes np.float64; repr round-trips, NaN/inf allowed
            return float(x)
        if isinstance(x, int):
            return int(x)
        if isinstance(x, (np.ndarray, np.generic)):
            a = np.asarray(x)
            if a.dtype.hasobject:
                raise TypeError("object arrays cannot be serialised")
            raw = np.ascontiguousarray(a).tobytes()
            blobs.append(raw)
            d = {"__ndarray__": [offset[0], len(raw)], "dtype": a.dtype.str, "shape": list(a.shape),
                 "scalar": isinstance(x, np.generic)}
            offset[0] += len(raw)
            return d
        if isinstance(x, complex):
            return {"__complex__": [x.real, x.imag]}
        if isinstance(x, tuple):
            return {"__tuple__": [enc(i) for i in x]}
        if isinstance(x, list):
            return [enc(i) for i in x]
        if isinstance(x, dict):
            if not all(isinstance(k, str) for k in x):
                raise TypeError("state dict keys must be strings")
            if any(k.startswith("__") and k.endswith("__") for k in x):
                return {"__dict__": {k: enc(i) for k, i in x.items()}}
            return {k: enc(i) for k, i in x.items()}
        raise TypeError(f"cannot serialise a {type(x).__name__} in an FMU state")

    header = json.dumps(enc(state), allow_nan=True, separators=(",", ":")).encode("utf-8")
    return _MAGIC + struct.pack("<Q", len(header)) + header + b"".join(blobs)


def state_from_bytes(data: bytes) -> Any:
    """Inverse of state_to_bytes; raises ValueError on malformed input."""
    data = bytes(data)
    if not data.startswith(_MAGIC):
        raise ValueError("not a serialised fracgear FMU state (bad magic)")
    pos = len(_MAGIC)
    if len(data) < pos + 8:
        raise ValueError("truncated FMU state")
    (n,) = struct.unpack_from("<Q", data, pos)
    pos += 8
    if len(data) < pos + n:
        raise ValueError("truncated FMU state")
    try:
        tree = json.loads(data[pos:pos + n].decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"corrupt FMU state header: {e}") from None
    blob = memoryview(data)[pos + n:]

    def dec(x):
        if isinstance(x, list):
            return [dec(i) for i in x]
        if isinstance(x, dict):
            if "__ndarray__" in x:
                off, size = x["__ndarray__"]
                if off < 0 or size < 0 or off + size > len(blob):
                    raise ValueError("corrupt FMU state: array outside the data")
                dt = np.dtype(x["dtype"])
                if dt.hasobject:
                    raise ValueError("corrupt FMU state: object array")
                a = np.frombuffer(blob[off:off + size], dtype=dt).reshape(x["shape"]).copy()
                return a[()] if x.get("scalar") else a
            if "__complex__" in x:
                return complex(*x["__complex__"])
            if "__tuple__" in x:
                return tuple(dec(i) for i in x["__tuple__"])
            if "__dict__" in x:
                return {k: dec(i) for k, i in x["__dict__"].items()}
            return {k: dec(i) for k, i in x.items()}
        return x

    try:
        return dec(tree)
    except (TypeError, KeyError) as e:
        raise ValueError(f"corrupt FMU state: {e}") from None


def fmu_state_to_bytes(state: Any, state_format: str) -> bytes:
    """state_to_bytes that never raises: a failure gives a serialised "invalid" state of `state_format`."""
    try:
        return state_to_bytes(state)
    except Exception as e:
        return state_to_bytes({"format": state_format, "invalid": f"serialisation failed: {e}"})


def fmu_state_from_bytes(data: bytes, state_format: str) -> Any:
    """state_from_bytes that never raises: a failure gives an "invalid" state of `state_format`."""
    try:
        return state_from_bytes(data)
    except Exception as e:
        return {"format": state_format, "invalid": f"deserialisation failed: {e}"}
