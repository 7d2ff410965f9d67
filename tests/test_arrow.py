"""numpy columns to Arrow from their buffers (tiremu/common/arrow.py), against
``pyarrow.array`` of the same values as the reference."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tiremu.common import arrow


def _same(ours: pa.Array, reference: pa.Array | pa.ChunkedArray) -> None:
    if isinstance(reference, pa.ChunkedArray):
        reference = reference.combine_chunks()
    assert ours.type == reference.type
    assert ours.null_count == reference.null_count
    assert ours.to_pylist() == reference.to_pylist()


@pytest.mark.parametrize(
    "dtype", [np.float64, np.float32, np.int64, np.int32, np.uint16, np.uint8, np.bool_]
)
def test_numbers_with_and_without_nulls(dtype: type) -> None:
    rng = np.random.default_rng(7)
    values: np.ndarray = (rng.random(1000) * 200).astype(dtype)
    null = rng.random(1000) < 0.3
    _same(arrow.array(values), pa.array(values))
    _same(arrow.array(values, null), pa.array(values, mask=null))
    _same(arrow.array(values, np.zeros(1000, np.bool_)), pa.array(values))
    _same(arrow.array(values[::3]), pa.array(values[::3]))  # not contiguous


def test_nan_stays_a_number_and_null_is_null() -> None:
    values = np.array([1.0, np.nan, 3.0])
    got = arrow.array(values, np.array([False, False, True]))
    assert got.null_count == 1
    assert np.isnan(got[1].as_py()) and got[2].as_py() is None


@given(st.lists(st.tuples(st.text(max_size=12), st.booleans()), max_size=50))
def test_texts_of_any_characters(drawn: list[tuple[str, bool]]) -> None:
    texts = [t for t, _ in drawn]
    null = np.array([n for _, n in drawn], np.bool_)
    for column in (np.array(texts, dtype=object), texts):
        _same(arrow.strings(column, null), pa.array(texts, pa.string(), mask=null))
    if texts and not any(t.endswith("\0") for t in texts):  # numpy "U" drops a trailing NUL
        _same(arrow.array(np.array(texts)), pa.array(texts, pa.string()))


def test_none_among_objects_is_null() -> None:
    column = np.array(["a", None, "é"], dtype=object)
    _same(arrow.array(column), pa.array(column.tolist(), pa.string()))


def test_dictionary_of_codes() -> None:
    codes = np.array([2, 0, 1, 1], np.int32)
    got = arrow.dictionary(codes, ["a", "b", "é"], np.array([False, True, False, False]))
    assert got.to_pylist() == ["é", None, "b", "b"]
    assert arrow.dictionary(np.zeros(2, np.int32), []).to_pylist() == ["", ""]


def test_what_it_cannot_write_faithfully_is_refused() -> None:
    """Never a silently wrong column: other kinds, a foreign byte order, more than one
    dimension, a mask of another length, an object that is not a text."""
    with pytest.raises(ValueError, match="no Arrow column for numpy dtype"):
        arrow.array(np.array([1, 2], "datetime64[s]"))
    with pytest.raises(ValueError, match="1-d >f8"):
        arrow.array(np.array([1.0, 2.5], ">f8"))
    with pytest.raises(ValueError, match="2-d"):
        arrow.array(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="null mask of shape"):
        arrow.array(np.arange(3.0), np.zeros(2, np.bool_))
    with pytest.raises(ValueError, match="sequence item 1"):
        arrow.array(np.array(["a", 1], dtype=object))
