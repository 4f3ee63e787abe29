"""Arrow columns from Python values or numpy arrays, without importing pandas.

``pyarrow.array`` imports pandas (when installed) on its first call to ask whether the input is a
pandas object: 0.3-0.5 s of an ``agpipe plan`` that never touches pandas. The writers of the plan
layout build their columns here instead, from the Arrow buffers directly (a validity bitmap and
the values; offsets and UTF-8 bytes for strings), for the types of :mod:`agpipe.outputs.schema`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pyarrow as pa

__all__ = ["arrow_column", "arrow_table"]

_NUMPY = {
    pa.int8(): np.int8,
    pa.int32(): np.int32,
    pa.int64(): np.int64,
    pa.float32(): np.float32,
    pa.float64(): np.float64,
}


def _bits(mask: np.ndarray) -> pa.Buffer:
    return pa.py_buffer(np.packbits(mask.astype(np.bool_), bitorder="little").tobytes())


def arrow_column(values: Sequence[Any] | np.ndarray, dtype: pa.DataType) -> pa.Array:
    """An Arrow array of ``dtype`` holding ``values`` (``None`` is null; NaN stays a float)."""
    n = len(values)
    valid: np.ndarray | None = None
    data: Sequence[Any] | np.ndarray = values
    if not (isinstance(values, np.ndarray) and values.dtype != object):
        data = list(values)
        valid = np.array([v is not None for v in data], dtype=np.bool_)
    validity = None if valid is None or valid.all() else _bits(valid)
    nulls = 0 if valid is None else int(n - valid.sum())
    if dtype in _NUMPY:
        filled = data if valid is None else [v if v is not None else 0 for v in data]
        arr = np.ascontiguousarray(np.asarray(filled, dtype=_NUMPY[dtype]))
        return pa.Array.from_buffers(dtype, n, [validity, pa.py_buffer(arr)], null_count=nulls)
    if dtype == pa.bool_():
        flags = np.asarray(
            [bool(v) if v is not None else False for v in data], dtype=np.bool_
        ).reshape(-1)
        return pa.Array.from_buffers(dtype, n, [validity, _bits(flags)], null_count=nulls)
    if dtype == pa.string():
        encoded = [b"" if v is None else str(v).encode() for v in data]
        offsets = np.zeros(n + 1, dtype=np.int32)
        np.cumsum([len(b) for b in encoded], out=offsets[1:])
        body = pa.py_buffer(b"".join(encoded))
        return pa.Array.from_buffers(
            dtype, n, [validity, pa.py_buffer(offsets), body], null_count=nulls
        )
    if pa.types.is_timestamp(dtype):
        ints = [0 if v is None else int(v) for v in data]
        raw = pa.Array.from_buffers(
            pa.int64(), n, [validity, pa.py_buffer(np.asarray(ints, dtype=np.int64))], nulls
        )
        return raw.view(dtype)
    raise TypeError(f"no pandas-free Arrow column for type {dtype}")


def arrow_table(columns: Mapping[str, Sequence[Any] | np.ndarray], schema: pa.Schema) -> pa.Table:
    """A table of ``schema`` from its columns' values (missing columns are an error)."""
    arrays = [arrow_column(columns[f.name], f.type) for f in schema]
    return pa.Table.from_arrays(arrays, schema=schema)
