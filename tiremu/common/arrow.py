"""numpy columns as Arrow arrays, built from their buffers.

``pyarrow.array`` imports pandas (where installed) at its first call, to ask whether its
argument is a pandas object: about 0.3 s of every `tiremu decode` or `tiremu estimate`
that writes Parquet, for nothing such a run uses. These build the same arrays from the
numpy buffers, so no command imports pandas to write Parquet or CSV.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

_MAX_TEXT = 2**31 - 1  # Arrow's string type: 32-bit offsets


def array(values: NDArray[Any], null: NDArray[np.bool_] | None = None) -> Any:
    """``values`` (1-d: bool, integer, float or str) as an Arrow array of the matching type
    (str: ``string``), null where ``null`` is true. Raises ValueError for other kinds."""
    import pyarrow as pa

    n = values.shape[0]
    validity, nulls = _validity(null)
    kind = values.dtype.kind
    if kind in "UO":
        return strings(values.tolist() if kind == "O" else values, null)
    if kind == "b":
        bits = np.packbits(values, bitorder="little")
        return pa.Array.from_buffers(pa.bool_(), n, [validity, pa.py_buffer(bits)], nulls)
    if kind not in "iuf":
        raise ValueError(f"no Arrow column for numpy dtype {values.dtype}")
    data = np.ascontiguousarray(values)
    kind_type = pa.from_numpy_dtype(data.dtype)
    return pa.Array.from_buffers(kind_type, n, [validity, pa.py_buffer(data)], nulls)


def strings(texts: Sequence[str] | NDArray[np.str_], null: NDArray[np.bool_] | None = None) -> Any:
    """``texts`` as an Arrow ``string`` array (UTF-8), null where ``null`` is true."""
    import pyarrow as pa

    validity, nulls = _validity(null)
    offsets, data = _utf8(texts)
    buffers = [validity, pa.py_buffer(offsets), pa.py_buffer(data)]
    return pa.Array.from_buffers(pa.string(), offsets.shape[0] - 1, buffers, nulls)


def dictionary(
    codes: NDArray[np.integer[Any]], names: Sequence[str], null: NDArray[np.bool_] | None = None
) -> Any:
    """A dictionary array: ``names[codes[i]]`` in row i (``names`` empty: one ""), null
    where ``null`` is true."""
    import pyarrow as pa

    return pa.DictionaryArray.from_arrays(array(codes, null), strings(list(names) or [""]))


def _validity(null: NDArray[np.bool_] | None) -> tuple[Any, int]:
    """Arrow's validity bitmap of a null mask and its null count (None, 0: no nulls)."""
    import pyarrow as pa

    if null is None:
        return None, 0
    nulls = int(np.count_nonzero(null))
    if not nulls:
        return None, 0
    return pa.py_buffer(np.packbits(~null, bitorder="little")), nulls


def _utf8(texts: Sequence[str] | NDArray[np.str_]) -> tuple[NDArray[np.int32], bytes]:
    """Arrow's 32-bit offsets and the UTF-8 bytes of ``texts``."""
    items = texts.tolist() if isinstance(texts, np.ndarray) else list(texts)
    joined = "".join(items)
    if joined.isascii():  # one character a byte: the lengths are the texts' own
        return _offsets(np.fromiter(map(len, items), np.int64, len(items))), joined.encode()
    encoded = [t.encode() for t in items]
    return _offsets(np.fromiter(map(len, encoded), np.int64, len(encoded))), b"".join(encoded)


def _offsets(lengths: NDArray[np.integer[Any]]) -> NDArray[np.int32]:
    total = int(lengths.sum()) if lengths.size else 0
    if total > _MAX_TEXT:
        raise ValueError(f"{total} bytes of text is more than one Arrow string array holds")
    offsets = np.zeros(lengths.shape[0] + 1, np.int32)
    np.cumsum(lengths, out=offsets[1:])
    return offsets
