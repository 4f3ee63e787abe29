"""Rows of SQLite table leaf pages, read straight from the file bytes (for a cut-short database).

SQLite reaches rows through interior B-tree pages, and those of a large table are written late,
so a truncated file usually loses them and SQLite reads nothing. The leaf pages that survive
still hold complete rows. This reads them by the file format
(https://www.sqlite.org/fileformat2.html): page type 13 is a table leaf, a cell is (payload
length, rowid, record), a record is a header of serial types and then the values, and a payload
too large for its page continues in a chain of overflow pages.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from typing import NamedTuple

__all__ = ["LeafCell", "SqlitePages", "Value"]

Value = int | float | bytes | str | None
_TABLE_LEAF = 13


class LeafCell(NamedTuple):
    """A cell of a table leaf page: the row id and where its payload length starts."""

    rowid: int
    pos: int


def _varint(buf: bytes, pos: int) -> tuple[int, int]:
    value = 0
    for i in range(9):
        byte = buf[pos + i]
        if i == 8:
            return (value << 8) | byte, pos + 9
        value = (value << 7) | (byte & 0x7F)
        if byte < 0x80:
            return value, pos + i + 1
    raise AssertionError("unreachable")  # the loop returns by the ninth byte


class SqlitePages:
    """The leaf rows of a SQLite database held in ``buf`` (possibly cut short)."""

    def __init__(self, buf: bytes) -> None:
        if len(buf) < 100 or buf[:16] != b"SQLite format 3\0":
            raise ValueError("not a SQLite database (bad header)")
        size = struct.unpack_from(">H", buf, 16)[0]
        self.page_size = 65536 if size == 1 else size
        self.usable = self.page_size - buf[20]
        self.buf = buf
        self.pages = len(buf) // self.page_size  # complete pages only

    def _page(self, number: int) -> int:
        return (number - 1) * self.page_size

    def cells(self) -> Iterator[LeafCell]:
        """Every cell of every complete table leaf page, in file order."""
        buf = self.buf
        for number in range(1, self.pages + 1):
            start = self._page(number)
            header = start + (100 if number == 1 else 0)
            if buf[header] != _TABLE_LEAF:
                continue
            count = struct.unpack_from(">H", buf, header + 3)[0]
            for i in range(count):
                offset = struct.unpack_from(">H", buf, header + 8 + 2 * i)[0]
                if not 8 <= offset < self.page_size:
                    continue  # a damaged pointer
                pos = start + offset
                try:
                    _, after = _varint(buf, pos)
                    rowid, _ = _varint(buf, after)
                except IndexError:
                    continue
                yield LeafCell(rowid, pos)

    def _payload(self, pos: int) -> bytes | None:
        buf = self.buf
        total, pos = _varint(buf, pos)
        _, pos = _varint(buf, pos)
        usable = self.usable
        most = usable - 35
        if total <= most:
            local = total
        else:
            least = ((usable - 12) * 32 // 255) - 23
            local = least + (total - least) % (usable - 4)
            local = local if local <= most else least
        data = bytearray(buf[pos : pos + local])
        if local == total:
            return bytes(data)
        page = struct.unpack_from(">I", buf, pos + local)[0]
        while len(data) < total:
            if not 1 <= page <= self.pages:
                return None  # the overflow chain runs into the lost part
            start = self._page(page)
            page = struct.unpack_from(">I", buf, start)[0]
            data += buf[start + 4 : start + 4 + min(usable - 4, total - len(data))]
        return bytes(data)

    def record(self, cell: LeafCell) -> list[Value] | None:
        """The values of a cell's record (``None`` when its payload is not all there)."""
        try:
            payload = self._payload(cell.pos)
        except (IndexError, struct.error):
            return None
        if payload is None:
            return None
        try:
            return _decode(payload)
        except (IndexError, struct.error, UnicodeDecodeError):
            return None


_FIXED = {1: ">b", 2: ">h", 4: ">i", 6: ">q", 7: ">d"}


def _decode(payload: bytes) -> list[Value]:
    size, pos = _varint(payload, 0)
    types: list[int] = []
    while pos < size:
        serial, pos = _varint(payload, pos)
        types.append(serial)
    values: list[Value] = []
    pos = size
    for serial in types:
        if serial == 0:
            values.append(None)
        elif serial in _FIXED:
            fmt = _FIXED[serial]
            values.append(struct.unpack_from(fmt, payload, pos)[0])
            pos += struct.calcsize(fmt)
        elif serial in (3, 5):
            width = 3 if serial == 3 else 6
            values.append(int.from_bytes(payload[pos : pos + width], "big", signed=True))
            pos += width
        elif serial in (8, 9):
            values.append(serial - 8)
        elif serial >= 12:
            length = (serial - 12) // 2
            chunk = payload[pos : pos + length]
            if len(chunk) < length:
                raise IndexError("record runs past its payload")
            values.append(chunk if serial % 2 == 0 else chunk.decode())
            pos += length
        else:
            raise IndexError(f"reserved serial type {serial}")
    return values
