"""The one CSV reader of the user's tables (scenario CSVs, per-run facts tables).

Records are numbered by the line they start on, also when a quoted cell spans lines, so every
error names the line a user sees in an editor. Not UTF-8 text, an empty file or a quote left
open are one error each, raised as the caller's error type.
"""

from __future__ import annotations

import csv
from collections.abc import Iterator
from pathlib import Path
from typing import NamedTuple

from agpipe.errors import AgpipeError

__all__ = ["CsvRecord", "CsvTable", "read_csv_table"]


class CsvRecord(NamedTuple):
    """One record: the file line it starts on (1-based), its cells, and ``problem`` ("" when
    the record is usable)."""

    line: int
    cells: list[str]
    problem: str


class CsvTable(NamedTuple):
    """A CSV file's header (cells stripped) and its records below it, in file order."""

    path: Path
    columns: list[str]
    records: list[CsvRecord]

    def rows(self) -> Iterator[tuple[int, dict[str, str]]]:
        """``(line, {column: stripped cell})`` of every usable, non-blank record."""
        for rec in self.records:
            if not rec.problem and any(c.strip() for c in rec.cells):
                yield (
                    rec.line,
                    dict(zip(self.columns, (c.strip() for c in rec.cells), strict=False)),
                )


def read_csv_table(
    path: Path, what: str, error: type[AgpipeError], *, multiline_cells: bool = False
) -> CsvTable:
    """Read ``path`` (UTF-8, a BOM allowed) as a header and records. ``what`` names the table in
    errors ("scenarios", "runs table"); every problem with the whole file is one ``error``.
    A record whose quoted cell holds a line break is reported as a problem at its first line
    unless ``multiline_cells``; a quote left open is reported there and the lines it swallowed
    are read again as records of their own, so no good row is lost without a word."""
    try:
        data = path.read_bytes()
    except OSError as err:
        raise error(f"could not read the {what} {path}: {err.strerror or err}") from err
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        line = data.count(b"\n", 0, err.start) + 1
        raise error(
            f"{path}: not a readable CSV file: not UTF-8 text (line {line}, byte offset "
            f"{err.start}); save it as UTF-8"
        ) from err
    lines = text.splitlines(keepends=True)
    try:
        head_reader = csv.reader(lines)
        header = next(head_reader, None)
        if header is None:
            raise error(f"{path}: empty file (expected a header row)")
        columns = [c.strip() for c in header]
        records = list(_records(lines, head_reader.line_num, len(columns), multiline_cells))
    except csv.Error as err:
        raise error(f"{path}: not a readable CSV file: {err}") from err
    return CsvTable(path, columns, records)


def _records(
    lines: list[str], start: int, width: int, multiline_cells: bool
) -> Iterator[CsvRecord]:
    """Records from line ``start + 1`` on. A record that spans lines and does not have the
    header's ``width`` comes from a quote left open, which swallowed the rows after it."""
    while start < len(lines):
        reader = csv.reader(lines[start:])
        consumed = 0
        for record in reader:
            first = start + consumed + 1
            last = start + reader.line_num
            consumed = reader.line_num
            if last == first or not any("\n" in c or "\r" in c for c in record):
                yield CsvRecord(first, record, "")
                continue
            if len(record) == width:
                problem = (
                    ""
                    if multiline_cells
                    else f"line {first}: a quoted cell holds a line break (to line {last})"
                )
                yield CsvRecord(first, record, problem)
                continue
            yield CsvRecord(
                first,
                [],
                f"line {first}: a quote opened on this line is not closed before line {last}; "
                "the lines after it are read as rows of their own",
            )
            start = first  # again from the line after this record's first line
            break
        else:
            return
