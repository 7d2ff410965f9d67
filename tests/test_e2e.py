"""AUTOSAR E2E profile 11 (dbc.e2e) against docs/can-interface.md section 5."""

from __future__ import annotations

from itertools import combinations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tiremu.dbc.e2e import (
    COUNTER_MAX,
    E2EMode,
    E2EReceiver,
    E2EStatus,
    check,
    crc8,
    protect,
    protect_rows,
)

NIBBLE, BOTH = E2EMode.NIBBLE, E2EMode.BOTH_BYTES

VECTORS = [
    (BOTH, 0x0123, 0, "CC 00 00 00 00 00 00 00"),
    (BOTH, 0x0123, 1, "91 01 00 00 00 00 00 00"),
    (NIBBLE, 0x0123, 0, "2A 10 00 00 00 00 00 00"),
    (NIBBLE, 0x0123, 1, "77 11 00 00 00 00 00 00"),
]


def _id_bytes(data_id: int, mode: E2EMode) -> bytes:
    """The two Data ID bytes profile 11 feeds to the CRC."""
    return bytes([data_id & 0xFF, 0 if mode is NIBBLE else data_id >> 8])


def _flip(frame: bytes, *bits: int) -> bytes:
    """``frame`` with the given bit positions (0 = LSB of byte 0) inverted."""
    value = int.from_bytes(frame, "little")
    for bit in bits:
        value ^= 1 << bit
    return value.to_bytes(len(frame), "little")


@pytest.mark.parametrize(("mode", "data_id", "counter", "expected"), VECTORS)
def test_vectors(mode: E2EMode, data_id: int, counter: int, expected: str) -> None:
    frame = bytes.fromhex(expected)
    assert protect(bytes(8), data_id, counter, mode) == frame
    assert check(frame, data_id, mode)


def test_library_crc_anchors_polynomial() -> None:
    # Catalogue values (reveng): CRC-8/SAE-J1850, CRC-8/GSM-A (init 0), CRC-8/HITAG (xorout 0).
    assert crc8(b"123456789", init=0xFF, xor_out=0xFF) == 0x4B
    assert crc8(b"123456789") == 0x37
    assert crc8(b"123456789", init=0xFF) == 0xB4


@pytest.mark.parametrize(("mode", "data_id", "counter", "expected"), VECTORS)
def test_catalogue_sae_j1850_is_not_profile_11(
    mode: E2EMode, data_id: int, counter: int, expected: str
) -> None:
    frame = bytes.fromhex(expected)
    catalogue = crc8(_id_bytes(data_id, mode) + frame[1:], init=0xFF, xor_out=0xFF)
    assert catalogue != frame[0]
    wrong = bytes([catalogue]) + frame[1:]
    assert not check(wrong, data_id, mode)
    assert E2EReceiver(data_id, mode).receive(wrong) is E2EStatus.ERROR


def test_effective_crc_is_init_zero_over_id_and_payload() -> None:
    frame = protect(bytes(range(8)), 0x2A5, 7, NIBBLE)
    assert frame[0] == crc8(bytes([0xA5, 0x00]) + frame[1:])
    frame = protect(bytes(range(8)), 0xBEEF, 7, BOTH)
    assert frame[0] == crc8(bytes([0xEF, 0xBE]) + frame[1:])


@st.composite
def _protected(draw: st.DrawFn) -> tuple[bytes, bytes, int, int, E2EMode]:
    """A random payload, its protected frame, Data ID, counter and mode."""
    mode = draw(st.sampled_from(E2EMode))
    payload = draw(st.binary(min_size=2, max_size=8))
    data_id = draw(st.integers(0, 0xFFF if mode is NIBBLE else 0xFFFF))
    counter = draw(st.integers(0, COUNTER_MAX))
    return payload, protect(payload, data_id, counter, mode), data_id, counter, mode


@given(_protected())
def test_protect_then_check(case: tuple[bytes, bytes, int, int, E2EMode]) -> None:
    payload, frame, data_id, counter, mode = case
    assert check(frame, data_id, mode)
    assert len(frame) == len(payload)
    assert frame[2:] == payload[2:]
    assert frame[1] & 0x0F == counter
    high = (data_id >> 8) & 0x0F if mode is NIBBLE else payload[1] >> 4
    assert frame[1] >> 4 == high


@given(
    st.sampled_from(E2EMode),
    st.integers(2, 8).flatmap(
        lambda n: st.lists(
            st.tuples(st.binary(min_size=n, max_size=n), st.integers(0, 0xFFF), st.integers(0, 14)),
            min_size=1,
            max_size=40,
        )
    ),
)
def test_protect_rows_is_protect_row_by_row(
    mode: E2EMode, rows: list[tuple[bytes, int, int]]
) -> None:
    """Many rows at once (the CRC over the rows, past 16) as one row at a time (crc8)."""
    payloads, ids, counters = zip(*rows, strict=True)
    frames = np.frombuffer(b"".join(payloads), dtype=np.uint8).reshape(len(rows), -1)
    got = protect_rows(frames, np.array(ids), np.array(counters), mode)
    for row, (payload, data_id, counter) in zip(got, rows, strict=True):
        assert row.tobytes() == protect(payload, data_id, counter, mode)
        assert check(row.tobytes(), data_id, mode)


@given(_protected())
def test_protect_accepts_bytearray(case: tuple[bytes, bytes, int, int, E2EMode]) -> None:
    payload, frame, data_id, counter, mode = case
    assert protect(bytearray(payload), data_id, counter, mode) == frame
    assert check(bytearray(frame), data_id, mode)


FLIP_FRAMES = [
    (protect(bytes(8), 0x300, 0, NIBBLE), 0x300, NIBBLE),
    (protect(bytes.fromhex("00 00 D0 07 11 22 33 04"), 0x303, 9, NIBBLE), 0x303, NIBBLE),
    (protect(bytes([0xFF] * 8), 0x310, 14, NIBBLE), 0x310, NIBBLE),
    (protect(bytes.fromhex("00 A0 5A 5A 5A 5A 5A 5A"), 0xBEEF, 3, BOTH), 0xBEEF, BOTH),
]


@pytest.mark.parametrize(("frame", "data_id", "mode"), FLIP_FRAMES)
def test_every_one_and_two_bit_error_is_detected(frame: bytes, data_id: int, mode: E2EMode) -> None:
    assert check(frame, data_id, mode)
    bits = range(8 * len(frame))
    assert not [b for b in bits if check(_flip(frame, b), data_id, mode)]
    assert not [p for p in combinations(bits, 2) if check(_flip(frame, *p), data_id, mode)]


def test_nibble_mode_frame_identifies_its_12_bit_data_id() -> None:
    frame = protect(bytes.fromhex("00 00 12 34 56 78 9A BC"), 0x302, 5, NIBBLE)
    assert [i for i in range(0x1000) if check(frame, i, NIBBLE)] == [0x302]


def test_both_bytes_mode_frame_fits_256_data_ids() -> None:
    # The CRC is affine in the 16-bit Data ID, so exactly 2**16 / 2**8 IDs give the same CRC.
    frame = protect(bytes.fromhex("00 00 12 34 56 78 9A BC"), 0x0302, 5, BOTH)
    fitting = [i for i in range(0x10000) if check(frame, i, BOTH)]
    assert len(fitting) == 256
    assert 0x0302 in fitting


@pytest.mark.parametrize(
    ("frame", "data_id", "counter", "mode"),
    [
        (bytes(8), 0x300, 15, NIBBLE),
        (bytes(8), 0x300, -1, NIBBLE),
        (bytes(8), 0x1000, 0, NIBBLE),
        (bytes(8), 0x10000, 0, BOTH),
        (bytes(9), 0x300, 0, NIBBLE),
        (bytes(1), 0x300, 0, NIBBLE),
    ],
)
def test_protect_rejects_bad_arguments(
    frame: bytes, data_id: int, counter: int, mode: E2EMode
) -> None:
    with pytest.raises(ValueError):
        protect(frame, data_id, counter, mode)


def test_both_bytes_mode_accepts_16_bit_data_id() -> None:
    assert check(protect(bytes(8), 0x1000, 0, BOTH), 0x1000, BOTH)


# --- receiver -------------------------------------------------------------------------


def _frame(counter: int, data_id: int = 0x300) -> bytes:
    return protect(bytes.fromhex("00 00 D0 07 00 00 00 00"), data_id, counter, NIBBLE)


def _with_crc(frame: bytes, id_bytes: bytes) -> bytes:
    """``frame`` with a CRC that is right for ``id_bytes`` over its own bytes 1..7."""
    return bytes([crc8(id_bytes + frame[1:])]) + frame[1:]


def test_first_frame_is_initial() -> None:
    rx = E2EReceiver(0x300)
    assert rx.last is None
    assert rx.receive(_frame(7)) is E2EStatus.INITIAL
    assert rx.last == 7


def test_consecutive_counters_wrap_14_to_0() -> None:
    rx = E2EReceiver(0x300)
    rx.receive(_frame(12))
    statuses = [rx.receive(_frame(c)) for c in (13, 14, 0, 1)]
    assert statuses == [E2EStatus.OK] * 4
    assert rx.last == 1


def test_repeated_frame() -> None:
    rx = E2EReceiver(0x300)
    rx.receive(_frame(3))
    assert rx.receive(_frame(3)) is E2EStatus.REPEATED
    assert rx.receive(_frame(4)) is E2EStatus.OK


@pytest.mark.parametrize(
    ("max_delta", "last", "counter", "expected"),
    [
        (2, 3, 5, E2EStatus.OK_SOME_LOST),
        (2, 3, 6, E2EStatus.WRONG_SEQUENCE),
        (2, 14, 1, E2EStatus.OK_SOME_LOST),
        (2, 14, 2, E2EStatus.WRONG_SEQUENCE),
        (2, 5, 4, E2EStatus.WRONG_SEQUENCE),
        (5, 13, 3, E2EStatus.OK_SOME_LOST),
        (5, 13, 4, E2EStatus.WRONG_SEQUENCE),
        (14, 5, 4, E2EStatus.OK_SOME_LOST),
        (1, 5, 7, E2EStatus.WRONG_SEQUENCE),
    ],
)
def test_counter_gaps(max_delta: int, last: int, counter: int, expected: E2EStatus) -> None:
    rx = E2EReceiver(0x300, max_delta=max_delta)
    rx.receive(_frame(last))
    assert rx.receive(_frame(counter)) is expected
    assert rx.last == counter


def test_wrong_sequence_resynchronises() -> None:
    rx = E2EReceiver(0x300)
    rx.receive(_frame(0))
    assert rx.receive(_frame(9)) is E2EStatus.WRONG_SEQUENCE
    assert rx.receive(_frame(10)) is E2EStatus.OK


def test_counter_15_is_error_even_with_right_crc() -> None:
    rx = E2EReceiver(0x300)
    rx.receive(_frame(14))
    bad = _with_crc(bytes([0, 0x3F]) + bytes(6), bytes([0x00, 0x00]))
    assert check(bad, 0x300, NIBBLE)
    assert rx.receive(bad) is E2EStatus.ERROR
    assert rx.last == 14
    assert rx.receive(_frame(0)) is E2EStatus.OK


def test_wrong_data_id_nibble_is_error_even_with_right_crc() -> None:
    rx = E2EReceiver(0x300)
    rx.receive(_frame(1))
    # Data ID 0x200 has the same low byte: its CRC is right for 0x300, only the nibble differs.
    bad = _frame(2, data_id=0x200)
    assert bad[0] == crc8(bytes([0x00, 0x00]) + bad[1:])
    assert rx.receive(bad) is E2EStatus.ERROR
    assert rx.last == 1


def test_bad_crc_is_error_and_does_not_update_last() -> None:
    rx = E2EReceiver(0x300)
    rx.receive(_frame(1))
    bad = _flip(_frame(5), 0)
    assert rx.receive(bad) is E2EStatus.ERROR
    assert rx.last == 1
    assert rx.receive(_frame(2)) is E2EStatus.OK


def test_error_before_first_frame_keeps_receiver_initial() -> None:
    rx = E2EReceiver(0x300)
    assert rx.receive(_flip(_frame(5), 3)) is E2EStatus.ERROR
    assert rx.last is None
    assert rx.receive(_frame(6)) is E2EStatus.INITIAL


def test_frame_for_other_data_id_is_error() -> None:
    rx = E2EReceiver(0x301)
    assert rx.receive(_frame(0, data_id=0x300)) is E2EStatus.ERROR


@pytest.mark.parametrize("length", [0, 1, 9])
def test_wrong_length_is_error(length: int) -> None:
    assert E2EReceiver(0x300).receive(bytes(length)) is E2EStatus.ERROR


def test_both_bytes_receiver() -> None:
    rx = E2EReceiver(0xBEEF, BOTH)
    assert rx.receive(protect(bytes(8), 0xBEEF, 0, BOTH)) is E2EStatus.INITIAL
    assert rx.receive(protect(bytes(8), 0xBEEF, 1, BOTH)) is E2EStatus.OK
    assert rx.receive(protect(bytes(8), 0xBEEE, 2, BOTH)) is E2EStatus.ERROR


@pytest.mark.parametrize(("data_id", "max_delta"), [(0x300, 0), (0x300, 15), (0x1000, 2)])
def test_receiver_rejects_bad_arguments(data_id: int, max_delta: int) -> None:
    with pytest.raises(ValueError):
        E2EReceiver(data_id, NIBBLE, max_delta)
