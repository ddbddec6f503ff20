"""Reading numeric CSV tables with a header, failing with the file, line and reason (used by
the sensing datasets and by the gait and damper-bench inputs of envs/)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np


class CsvFormatError(ValueError):
    """A CSV is malformed; the message names the file, the line and what is wrong."""


def read_numeric_csv(
    path: Path, required: list[str], optional: tuple[str, ...] = (), text: tuple[str, ...] = ()
) -> dict[str, list]:
    """Read a CSV with a header; every column in `required` must be present and numeric
    (those in `text` are kept as text), the `optional` ones are read when present. Raises
    CsvFormatError with file and line."""
    path = Path(path)
    if not path.is_file():
        raise CsvFormatError(f"{path}: file not found")
    with path.open(newline="") as f:
        reader = csv.reader(f)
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
            if len(row) < len(header):
                raise CsvFormatError(f"{path}:{line_no}: {len(row)} cells, header has {len(header)}")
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
