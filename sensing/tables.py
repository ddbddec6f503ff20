"""Reading numeric CSV tables with a header, failing with the file, line and reason (used by
the sensing datasets and by the gait and damper-bench inputs of envs/)."""

from __future__ import annotations

import csv
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TextIO

import numpy as np


class CsvFormatError(ValueError):
    """A CSV is malformed; the message names the file, the line and what is wrong."""


def _not_utf8(path: Path) -> CsvFormatError:
    """The error for a file that is not UTF-8, at its first bad byte (the decoder's own message
    names neither the file nor the line)."""
    raw = path.read_bytes()
    try:
        raw.decode("utf-8")
    except UnicodeDecodeError as err:
        line = raw.count(b"\n", 0, err.start) + 1
        return CsvFormatError(
            f"{path}:{line}: byte 0x{raw[err.start]:02x} is not UTF-8; the file must be UTF-8 text"
        )
    return CsvFormatError(f"{path}: not UTF-8 text; the file must be UTF-8 text")  # rewritten since


class CheckedReader:
    """A csv reader whose malformed rows fail naming the file and the line: a cell past csv's
    field limit (131,072 characters; a 50 MB cell), a NUL byte. csv's own error names neither."""

    def __init__(self, path: Path, reader: Iterator[list[str]]) -> None:
        self.path = path
        self.reader = reader

    def __iter__(self) -> CheckedReader:
        return self

    def __next__(self) -> list[str]:
        try:
            return next(self.reader)
        except csv.Error as exc:
            raise CsvFormatError(f"{self.path}:{self.line_num}: not a CSV row ({str(exc)[:80]})") from None

    @property
    def line_num(self) -> int:
        return self.reader.line_num


def csv_rows(path: Path, f: TextIO) -> CheckedReader:
    """csv.reader(f), failing with file and line (see CheckedReader)."""
    return CheckedReader(Path(path), csv.reader(f))


def csv_dict_rows(path: Path, f: TextIO) -> csv.DictReader:
    """csv.DictReader(f), failing with file and line (see CheckedReader)."""
    reader = csv.DictReader(f)
    reader.reader = CheckedReader(Path(path), reader.reader)
    return reader


@contextmanager
def open_csv(path: Path) -> Iterator[TextIO]:
    """`path` opened for csv.reader as UTF-8 (a spreadsheet's byte-order mark is skipped); a
    missing file or one that is not UTF-8 fails naming the file."""
    path = Path(path)
    if not path.is_file():
        raise CsvFormatError(f"{path}: file not found")
    try:
        with path.open(newline="", encoding="utf-8-sig") as f:
            yield f
    except UnicodeDecodeError:
        raise _not_utf8(path) from None


def check_row_length(path: Path, line: int, row: list[str], header: list[str]) -> None:
    """A row needs a cell per header column; cells past the header must be empty (a value
    there belongs to no column and would be lost)."""
    if len(row) < len(header):
        raise CsvFormatError(f"{path}:{line}: {len(row)} cells, header has {len(header)}")
    past = next((k for k in range(len(header), len(row)) if row[k].strip()), None)
    if past is not None:
        raise CsvFormatError(
            f"{path}:{line}: {len(row)} cells, header has {len(header)}; "
            f"cell {past + 1} ({row[past].strip()[:40]!r}) is past the last column"
        )


def read_numeric_csv(
    path: Path, required: list[str], optional: tuple[str, ...] = (), text: tuple[str, ...] = ()
) -> dict[str, list]:
    """Read a CSV with a header; every column in `required` must be present and numeric
    (those in `text` are kept as text), the `optional` ones are read when present. Raises
    CsvFormatError with file and line."""
    path = Path(path)
    with open_csv(path) as f:
        reader = csv_rows(path, f)
        try:
            header = [h.strip() for h in next(reader)]
        except StopIteration:
            raise CsvFormatError(f"{path}:1: empty file, expected a header row") from None
        missing = [c for c in required if c not in header]
        if missing:
            raise CsvFormatError(
                f"{path}:1: missing column(s) {', '.join(missing)}; header has {', '.join(header)}"
            )
        idx = {c: header.index(c) for c in [*required, *(c for c in optional if c in header)]}
        out: dict[str, list] = {c: [] for c in idx}
        for line_no, row in enumerate(reader, start=2):
            if not row or all(not cell.strip() for cell in row):
                continue
            check_row_length(path, line_no, row, header)
            for c, i in idx.items():
                cell = row[i].strip()
                if c in text:
                    out[c].append(cell)
                    continue
                try:
                    value = float(cell)
                except ValueError:
                    raise CsvFormatError(
                        f"{path}:{line_no}: {cell!r} in column {c} is not a number"
                    ) from None
                if not np.isfinite(value):
                    raise CsvFormatError(f"{path}:{line_no}: NaN or infinite value {cell!r} in column {c}")
                out[c].append(value)
    if not out[required[0]]:
        raise CsvFormatError(f"{path}: no data rows")
    return out
