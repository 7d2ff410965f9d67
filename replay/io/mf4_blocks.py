"""The block structure of an ``.mf4`` file, checked before asammdf reads it.

asammdf sizes its allocations by the file's own fields: a block's length, a channel
group's cycle count and record size, a DZ block's inflated size. A damaged field makes
it allocate what the field says (two changed bytes of a cycle count took 300 MB for a
10 kB file). :func:`check_blocks` walks the block graph from the header (ASAM MDF 4.1:
identification, HD, DG, CG, CN, CA and the data blocks DT, DZ, DL, HL) and refuses the
file unless every allocation those fields size is bounded by the file:

- the file is a finalised MDF 4 file (asammdf finalises an unfinalised one first,
  rewriting the fields checked);
- every link is 0 or the offset of a block within the file: ``##`` and two capitals,
  a length that holds its header and links;
- no chain of next links (DG, CG, CN, DL, ...) comes back to itself;
- a DZ block's deflated data lies within the block, and it inflates to at most
  :data:`MAX_MF4_BLOCK_BYTES` and at most :data:`DEFLATE_MAX_RATIO` times its size;
- a data list's links are its count of data blocks;
- the records of a data group's channel groups (cycles x (record ID + data +
  invalidation bytes)) fit in the data of the group's data blocks;
- a channel's bytes lie within its record, an array's elements within the record.
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO, Final

from tiremu.replay.io.frames import LogError

__all__ = ["DEFLATE_MAX_RATIO", "MAX_MF4_BLOCK_BYTES", "MAX_MF4_LINKS", "check_blocks"]

MAX_MF4_BLOCK_BYTES: Final = 64 << 20  # the inflated data of one DZ block
MAX_MF4_LINKS: Final = 1 << 20  # the links of one block (a DL of 2^20 data blocks)
DEFLATE_MAX_RATIO: Final = 1032  # deflate's largest inflated/deflated size ratio
_HEADER: Final = struct.Struct("<4s4xQQ")  # block ID, length, link count
_DATA_READ: Final = 64  # bytes of a block's data after its links that the checks use
_CHAINS: Final = frozenset((b"DG", b"CG", b"CN", b"DL", b"AT", b"CH", b"EV", b"SR", b"FH"))
_LEAVES: Final = frozenset((b"DT", b"DZ", b"SD", b"RD", b"DV", b"DI"))  # a DL's data blocks
_FIXED_CHANNELS: Final = frozenset((0, 1, 2, 4, 5))  # types with bytes in the record
_CG_VLSD: Final = 1  # channel group flag: variable-length signal data records


@dataclass(frozen=True)
class _Block:
    kind: bytes  # the two letters after ``##``
    pos: int
    length: int
    links: tuple[int, ...]
    data: bytes  # the first bytes after the links (up to _DATA_READ)

    def field(self, fmt: str, offset: int) -> tuple[int, ...]:
        """The fields ``fmt`` at ``offset`` of the block's data (zeros past its end)."""
        size = struct.calcsize(fmt)
        raw = self.data[offset : offset + size]
        return struct.unpack(fmt, raw.ljust(size, b"\0"))

    @property
    def data_at(self) -> int:
        """The byte offset of the block's data in the file."""
        return self.pos + 24 + 8 * len(self.links)


class _Walk:
    """The blocks of one file, read once each by offset."""

    def __init__(self, path: Path, f: BinaryIO) -> None:
        self.path = path
        self.f = f
        self.size = os.fstat(f.fileno()).st_size
        self.blocks: dict[int, _Block] = {}

    def fail(self, what: str, pos: int) -> LogError:
        return LogError(self.path, f"damaged MF4 file: {what}", f"byte offset {pos}")

    def block(self, pos: int, kinds: frozenset[bytes] | None = None, by: int = 0) -> _Block:
        """The block at ``pos``, checked to lie within the file; ``by``: the byte offset
        of the link to it."""
        b = self.blocks.get(pos)
        if b is None:
            b = self._read(pos, by)
            self.blocks[pos] = b
        if kinds is not None and b.kind not in kinds:
            want = "/".join(sorted(k.decode() for k in kinds))
            raise self.fail(f"a {want} block expected, ##{b.kind.decode(errors='replace')}", pos)
        return b

    def _read(self, pos: int, by: int) -> _Block:
        if not 64 <= pos <= self.size - _HEADER.size:
            raise self.fail(f"a link to {pos} outside the file's {self.size} bytes", by)
        self.f.seek(pos)
        head = self.f.read(_HEADER.size)
        ident, length, n_links = _HEADER.unpack(head)
        if ident[:2] != b"##" or not ident[2:].isalpha() or not ident[2:].isupper():
            raise self.fail(f"a link to {pos}, where no block starts", by)
        if n_links > (length - 24) // 8 or length < 24 or pos + length > self.size:
            raise self.fail(
                f"a block of {length} bytes and {n_links} links, past the file's end", pos
            )
        if n_links > MAX_MF4_LINKS:
            raise self.fail(f"a block of {n_links} links (MAX_MF4_LINKS {MAX_MF4_LINKS})", pos)
        rest = self.f.read(min(length - 24, 8 * n_links + _DATA_READ))
        links = struct.unpack_from(f"<{n_links}Q", rest)
        return _Block(ident[2:], pos, length, links, rest[8 * n_links :])


def check_blocks(path: Path) -> None:
    """Raise :class:`LogError` (at the damaged field's byte offset) unless the MDF 4 block
    structure of ``path`` bounds asammdf's allocations (see the module docstring)."""
    try:
        f = open(path, "rb")  # noqa: SIM115 - closed below
    except OSError as exc:
        raise LogError(path, f"cannot open: {exc.strerror}", "byte offset 0") from None
    with f:
        walk = _Walk(path, f)
        ident = f.read(64)
        if len(ident) < 64 or ident[:8] != b"MDF     " or ident[8:9] != b"4":
            raise walk.fail("no finalised MDF 4 identification block", 0)
        if ident[60:64] != bytes(4):  # asammdf would rewrite the blocks it checked
            raise walk.fail(
                f"an unfinalised MDF file (flags 0x{ident[60:64].hex()}: its logger stopped "
                "before closing it); finalise it first, e.g. asammdf's MDF(path).save(new "
                "path), and read that",
                60,
            )
        _all_blocks(walk)
        hd = walk.block(64, frozenset((b"HD",)))
        for dg in _chain(walk, hd.links[0] if hd.links else 0, b"DG", hd.pos + 24):
            _check_data_group(walk, dg)


def _all_blocks(walk: _Walk) -> None:
    """Read every block linked from the header; refuse a loop of next links."""
    todo = [(64, 0)]
    while todo:
        pos, by = todo.pop()
        if pos in walk.blocks:
            continue
        b = walk.block(pos, by=by)
        todo.extend((link, pos + 24 + 8 * i) for i, link in enumerate(b.links) if link)
    state: dict[int, int] = {}  # 1: on the chain being followed, 2: known to end
    for start, b in walk.blocks.items():
        chain: list[int] = []
        pos = start
        while pos and state.get(pos) is None and b.kind in _CHAINS:
            state[pos] = 1
            chain.append(pos)
            nxt = walk.blocks[pos].links[0] if walk.blocks[pos].links else 0
            if nxt and walk.blocks[nxt].kind != b.kind:
                raise walk.fail(f"a next link to a ##{walk.blocks[nxt].kind.decode()} block", pos)
            pos = nxt
        if pos and state.get(pos) == 1:
            raise walk.fail(f"a chain of ##{b.kind.decode()} blocks that loops", pos)
        for p in chain:
            state[p] = 2


def _chain(walk: _Walk, pos: int, kind: bytes, by: int) -> list[_Block]:
    """The blocks of a next-link chain (no loop: :func:`_all_blocks`)."""
    out: list[_Block] = []
    while pos:
        b = walk.block(pos, frozenset((kind,)), by)
        out.append(b)
        by, pos = pos + 24, (b.links[0] if b.links else 0)
    return out


def _check_data_group(walk: _Walk, dg: _Block) -> None:
    """A data group's channel groups: their records fit in its data and hold their
    channels."""
    if len(dg.links) < 4:
        raise walk.fail(f"a DG block with {len(dg.links)} links", dg.pos)
    (record_id,) = dg.field("<B", 0)
    have = _data_bytes(walk, dg.links[2], dg.pos + 40)
    need = 0
    for cg in _chain(walk, dg.links[1], b"CG", dg.pos + 32):
        if len(cg.links) < 6:
            raise walk.fail(f"a CG block with {len(cg.links)} links", cg.pos)
        cycles, flags, _sep, data_bytes, inval_bytes = cg.field("<8xQHH4xII", 0)
        record = record_id + (4 if flags & _CG_VLSD else data_bytes + inval_bytes)
        need += cycles * record
        if need > have:
            raise walk.fail(
                f"{cycles} records of {record} bytes, more than the {have} bytes of data",
                cg.data_at + 8,
            )
        if not flags & _CG_VLSD:
            _check_channels(walk, cg.links[1], data_bytes, cg.pos + 32)


def _check_channels(walk: _Walk, first: int, data_bytes: int, by: int) -> None:
    """Every channel of a chain (and of its compositions) lies within the record."""
    todo = [(first, by)]
    seen: set[int] = set()
    while todo:
        pos, by = todo.pop()
        for cn in _chain(walk, pos, b"CN", by):
            if cn.pos in seen:
                break
            seen.add(cn.pos)
            if len(cn.links) < 8:
                raise walk.fail(f"a CN block with {len(cn.links)} links", cn.pos)
            kind, _sync, _dtype, bit_offset, byte_offset, bit_count = cn.field("<BBBBII", 0)
            end = byte_offset + (bit_offset + bit_count + 7) // 8
            if kind in _FIXED_CHANNELS and end > data_bytes:
                raise walk.fail(
                    f"a channel up to byte {end} of a {data_bytes}-byte record", cn.data_at + 4
                )
            if cn.links[1]:
                part = walk.block(cn.links[1], frozenset((b"CN", b"CA")), cn.pos + 32)
                if part.kind == b"CA":
                    _check_array(walk, part, data_bytes)
                else:
                    todo.append((part.pos, cn.pos + 32))


def _check_array(walk: _Walk, ca: _Block, data_bytes: int) -> None:
    """An array's elements (at least a byte each) fit in the record."""
    (ndim,) = ca.field("<2xH", 0)
    dims_at = ca.data_at + 16
    if dims_at + 8 * ndim > ca.pos + ca.length:
        raise walk.fail(f"a CA block of {ndim} dimensions past its end", ca.pos)
    walk.f.seek(dims_at)
    count = 1
    for (size,) in struct.iter_unpack("<Q", walk.f.read(8 * ndim)):
        count *= size
        if count > max(data_bytes, 1):
            raise walk.fail(f"an array of more elements than its {data_bytes}-byte record", dims_at)


def _data_bytes(walk: _Walk, pos: int, by: int) -> int:
    """The data bytes of a data group's data link: a DT/SD/RD/DV/DI block, a DZ block
    (its inflated size), a DL list of them or an HL header of a list."""
    if not pos:
        return 0
    b = walk.block(pos, _LEAVES | {b"DL", b"HL"}, by)
    if b.kind == b"DZ":
        (inflated, deflated) = b.field("<8xQQ", 0)
        if b.data_at + 24 + deflated > b.pos + b.length:
            raise walk.fail(f"a DZ block's {deflated} deflated bytes past its end", b.data_at + 16)
        if inflated > MAX_MF4_BLOCK_BYTES or inflated > DEFLATE_MAX_RATIO * max(deflated, 1):
            raise walk.fail(
                f"a DZ block that would inflate {deflated} bytes to {inflated} "
                f"(MAX_MF4_BLOCK_BYTES {MAX_MF4_BLOCK_BYTES}, ratio {DEFLATE_MAX_RATIO})",
                b.data_at + 8,
            )
        return int(inflated)
    if b.kind == b"HL":  # the header of a DL list
        first = b.links[0] if b.links else 0
        if first:
            walk.block(first, frozenset((b"DL",)), b.pos + 24)
        return _data_bytes(walk, first, b.pos + 24)
    if b.kind == b"DL":
        total = 0
        for dl in _chain(walk, pos, b"DL", by):
            (count,) = dl.field("<4xI", 0)
            if count != len(dl.links) - 1:
                raise walk.fail(
                    f"a DL block of {count} blocks with {len(dl.links)} links", dl.data_at + 4
                )
            for i, link in enumerate(dl.links[1:], 1):
                walk.block(link, _LEAVES, dl.pos + 24 + 8 * i)
                total += _data_bytes(walk, link, dl.pos + 24 + 8 * i)
        return total
    return b.length - 24 - 8 * len(b.links)
