"""Typed numpy arrays in a JSON file: each as its dtype, its shape and its bytes (base64).

Nothing in them runs when read (unlike a pickle), and a wrong dtype, shape or length is refused.
"""

from __future__ import annotations

import base64
from typing import Any

import numpy as np

#: The dtypes an array may have: little-endian floats and integers.
DTYPES = {"<f8": np.float64, "<f4": np.float32, "<i8": np.int64, "<i4": np.int32}


def to_json(a: np.ndarray | None) -> dict | None:
    """{"dtype", "shape", "base64"} of an array of one of DTYPES (None for None)."""
    if a is None:
        return None
    a = np.ascontiguousarray(a)
    if a.dtype.str not in DTYPES:
        raise TypeError(f"arrays of {a.dtype} aren't written; one of {', '.join(DTYPES)}")
    return {"dtype": a.dtype.str, "shape": list(a.shape), "base64": base64.b64encode(a.tobytes()).decode("ascii")}


def from_json(entry: Any, name: str) -> np.ndarray | None:
    """The array of to_json's entry (None for None); ValueError naming `name` where it is not one."""
    if entry is None:
        return None
    if (not isinstance(entry, dict) or entry.get("dtype") not in DTYPES or not isinstance(entry.get("shape"), list)
            or not all(isinstance(n, int) and n >= 0 for n in entry["shape"]) or not isinstance(entry.get("base64"), str)):
        raise ValueError(f"{name}: not an array entry")
    data = base64.b64decode(entry["base64"], validate=True)
    dtype, shape = np.dtype(DTYPES[entry["dtype"]]), tuple(entry["shape"])
    if int(np.prod(shape)) * dtype.itemsize != len(data):
        raise ValueError(f"{name}: {len(data)} bytes for shape {shape} of {dtype}")
    return np.frombuffer(data, dtype=dtype).reshape(shape).copy()
