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
    """``values`` (1-d, native byte order: bool, integer, float, str, or objects that are
    str or None) as an Arrow array of the matching type (str: ``string``), null where
    ``null`` is true (and where an object is None). Raises ValueError for anything else."""
    import pyarrow as pa

    if values.ndim != 1 or not values.dtype.isnative:
        raise ValueError(f"no Arrow column for a {values.ndim}-d {values.dtype.str} array")
    n = values.shape[0]
    if null is not None and null.shape != (n,):
        raise ValueError(f"a null mask of shape {null.shape} for {n} values")
    validity, nulls = _validity(null)
    kind = values.dtype.kind
    if kind in "UO":
        return strings(values, null)
    if kind == "b":
        bits = np.packbits(values, bitorder="little")
        return pa.Array.from_buffers(pa.bool_(), n, [validity, pa.py_buffer(bits)], nulls)
    if kind not in "iuf":
        raise ValueError(f"no Arrow column for numpy dtype {values.dtype}")
    data = np.ascontiguousarray(values)
    kind_type = pa.from_numpy_dtype(data.dtype)
    return pa.Array.from_buffers(kind_type, n, [validity, pa.py_buffer(data)], nulls)


def strings(
    texts: Sequence[str | None] | NDArray[np.str_], null: NDArray[np.bool_] | None = None
) -> Any:
    """``texts`` as an Arrow ``string`` array (UTF-8), null where ``null`` is true or a
    text is None. Raises ValueError for an item that is neither str nor None."""
    import pyarrow as pa

    items = texts.tolist() if isinstance(texts, np.ndarray) else list(texts)
    if None in items:
        none = np.fromiter((t is None for t in items), np.bool_, len(items))
        null = none if null is None else null | none
        items = ["" if t is None else t for t in items]
    validity, nulls = _validity(null)
    offsets, data = _utf8(items)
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


def _utf8(items: list[Any]) -> tuple[NDArray[np.int32], bytes]:
    """Arrow's 32-bit offsets and the UTF-8 bytes of ``items``; ValueError if one is not a
    str."""
    try:
        joined = "".join(items)
    except TypeError as exc:  # names the item: "sequence item 3: expected str instance, ..."
        raise ValueError(f"no Arrow string column: {exc}") from None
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
