"""`ankle gait import`: curves published one CSV per quantity into the gait dataset format.

Public gait datasets commonly publish each quantity (ankle angle, ankle moment, vertical force,
CoP) as its own CSV: a `gait_pct` column with 101 rows over the gait cycle (0..100 %) and one
column per subject or trial. An optional second row starting with `unit` gives each column's
unit (otherwise the command's `--*-unit` option holds for the file). A metadata CSV gives each
subject's or trial's body mass, stride time and stance fraction (and optionally the walking
speed). The angle CSV's columns name the subjects or trials: the other curve files have those
columns and no others, and the metadata CSV one row for each and no others. Every problem is one
line naming the file, the line (row) and the column.
"""

from __future__ import annotations

import csv
import math
import os
import shutil
import uuid
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import yaml
from pydantic import ValidationError

from envs.gait_dataset import META_FILE, ConditionMeta, DatasetMeta, check_gait_pct, read_meta
from sensing.tables import CsvFormatError, check_row_length, csv_dict_rows, csv_rows, open_csv

ROWS = 101
# quantity: (column written, {unit: factor to the written unit})
QUANTITIES = {
    "angle": ("ankle_angle_deg", {"deg": 1.0, "rad": 180.0 / math.pi}),
    "moment": (None, {"Nm_per_kg": 1.0, "Nm": 1.0}),
    "grf": (None, {"N": 1.0, "bw": 1.0, "pct_bw": 0.01}),
    "cop": ("cop_fraction", {"fraction": 1.0, "pct": 0.01}),
}
WRITTEN = {
    ("moment", "Nm_per_kg"): "ankle_moment_Nm_per_kg",
    ("moment", "Nm"): "ankle_moment_Nm",
    ("grf", "N"): "grf_vertical_N",
    ("grf", "bw"): "grf_vertical_bw",
    ("grf", "pct_bw"): "grf_vertical_bw",
}
META_REQUIRED = ("condition", "body_mass_kg", "stride_time_s")
MAX_CONDITIONS = 2000  # subjects or trials of one import: each becomes a CSV of the dataset


def _shown(names: list[str], shown: int = 12) -> str:
    """A header for a one-line message: its first names and how many more."""
    more = f" (+{len(names) - shown} more)" if len(names) > shown else ""
    return ", ".join(n[:40] for n in names[:shown]) + more


def _unit_error(path: Path, line: int, column: str, unit: str, quantity: str) -> CsvFormatError:
    known = ", ".join(QUANTITIES[quantity][1])
    return CsvFormatError(
        f"{path}:{line}: column {column}: unknown unit {unit!r} for {quantity}; known: {known}"
    )


def _check_unique(path: Path, header: list[str]) -> None:
    """Of two columns with one name only one would be read; the other would be lost."""
    seen: dict[str, int] = {}
    for k, name in enumerate(header, start=1):
        if name in seen:
            raise CsvFormatError(
                f"{path}:1: column {name!r} is both column {seen[name]} and column {k}; "
                "each column needs its own name"
            )
        seen[name] = k


def _check_meta_ranges(path: Path, line: int, row: dict[str, str], entry: dict[str, float]) -> None:
    """The dataset format's limits (ConditionMeta), checked here so that a value out of range is
    reported against the user's metadata CSV, not the dataset.yaml written from it."""
    try:
        ConditionMeta(file="condition.csv", **entry)  # its ranges; the file comes later
    except ValidationError as err:
        first = err.errors()[0]
        column = str(first["loc"][0])
        value = repr(row.get(column))
        if column == "stance_pct" and not row.get(column):  # given as stance_fraction
            column = "stance_fraction"
            value = f"{row[column]!r} = stance_pct {entry['stance_pct']:g}"
        raise CsvFormatError(f"{path}:{line}: column {column}: {value}: {first['msg']}") from None


def _file_names(conditions: list[str], reference: Path) -> dict[str, str]:
    """Each condition's CSV in the dataset folder. Two conditions must not share a file (nor
    names differing only in case: one file on macOS and Windows), else one would overwrite the other."""
    names: dict[str, str] = {}
    owner: dict[str, str] = {}
    for c in conditions:
        names[c] = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in c) + ".csv"
        other = owner.setdefault(names[c].lower(), c)
        if other != c:
            same = names[c] if names[c] == names[other] else f"{names[other]} and {names[c]} (case ignored)"
            raise CsvFormatError(
                f"{reference}:1: columns {other!r} and {c!r} would both be written to {same}; a file name "
                "keeps letters, digits and - _ . (others become _); rename one of them"
            )
    return names


def read_quantity_csv(
    path: Path, quantity: str, unit: str
) -> tuple[np.ndarray, dict[str, tuple[str, np.ndarray]]]:
    """gait_pct and {column: (unit, values)} of one quantity file, checked row by row."""
    path = Path(path)
    if unit not in QUANTITIES[quantity][1]:
        known = ", ".join(QUANTITIES[quantity][1])
        raise CsvFormatError(f"--{quantity}-unit {unit!r} (for {path}): unknown unit; known: {known}")
    with open_csv(path) as f:
        rows = (r for r in csv_rows(path, f) if r and any(c.strip() for c in r))
        first = next(rows, None)
        if first is None:
            raise CsvFormatError(f"{path}:1: empty file, expected a header gait_pct,<subject>,...")
        header = [h.strip() for h in first]
        if len(header) - 1 > MAX_CONDITIONS:  # checked before the body is read
            raise CsvFormatError(
                f"{path}:1: {len(header) - 1} subject or trial columns; at most {MAX_CONDITIONS} "
                "(each becomes a file of the dataset)"
            )
        rows = [first, *rows]
    if "gait_pct" not in header:
        raise CsvFormatError(f"{path}:1: missing column gait_pct; header has {_shown(header)}")
    _check_unique(path, header)
    columns = [h for h in header if h != "gait_pct"]
    if not columns:
        raise CsvFormatError(f"{path}:1: no subject or trial columns beside gait_pct")
    units = dict.fromkeys(columns, unit)
    first_data = 1
    if len(rows) > 1 and rows[1] and rows[1][0].strip().lower() == "unit":
        first_data = 2
        for c, cell in zip(header, rows[1]):
            if c != "gait_pct" and cell.strip():
                units[c] = cell.strip()
                if units[c] not in QUANTITIES[quantity][1]:
                    raise _unit_error(path, 2, c, units[c], quantity)
    body = rows[first_data:]
    if len(body) != ROWS:
        raise CsvFormatError(
            f"{path}: {len(body)} data rows, expected {ROWS} (0..100 % of the gait cycle in 1 % steps)"
        )
    values = np.full((ROWS, len(header)), np.nan)
    for k, row in enumerate(body):
        line = first_data + k + 1
        check_row_length(path, line, row, header)
        for j, (c, cell) in enumerate(zip(header, row)):
            try:
                values[k, j] = float(cell)
            except ValueError:
                raise CsvFormatError(
                    f"{path}:{line}: column {c}: {cell.strip()[:40]!r} is not a number"
                ) from None
            if not math.isfinite(values[k, j]):
                raise CsvFormatError(f"{path}:{line}: column {c}: NaN or infinite value {cell.strip()!r}")
    index = {c: j for j, c in enumerate(header)}  # one pass: 100 k columns stay linear
    pct = values[:, index["gait_pct"]]
    check_gait_pct(path, pct, first_data_line=first_data + 1)
    return pct, {c: (units[c], values[:, index[c]]) for c in columns}


def csv_records(path: Path, reader: csv.DictReader) -> Iterator[tuple[int, dict[str, str]]]:
    """Each row of a DictReader as (the file's line, {column: stripped cell}); blank lines are
    skipped, and a value past the header is refused (check_row_length), never dropped."""
    for raw in reader:
        line = reader.line_num  # the file's line (DictReader skips blank ones)
        if None in raw:  # DictReader's key for cells past the header
            header = list(reader.fieldnames or [])
            check_row_length(path, line, [*(raw[h] or "" for h in header), *raw[None]], header)
        yield line, {k.strip(): (v or "").strip() for k, v in raw.items() if k}


def _meta_entry(path: Path, line: int, row: dict[str, str]) -> dict[str, float]:
    """One metadata row's numbers (stance_fraction given as stance_pct), checked in range."""
    entry = {}
    for c in ("body_mass_kg", "stride_time_s", "stance_pct", "stance_fraction", "walking_speed_m_s",
              "stride_time_sd_s"):  # fmt: skip
        if row.get(c):
            try:
                entry[c] = float(row[c])
            except ValueError:
                raise CsvFormatError(f"{path}:{line}: column {c}: {row[c][:40]!r} is not a number") from None
            if not math.isfinite(entry[c]):
                raise CsvFormatError(f"{path}:{line}: column {c}: NaN or infinite value")
    for c in ("body_mass_kg", "stride_time_s"):
        if c not in entry:
            raise CsvFormatError(f"{path}:{line}: column {c}: empty for condition {row['condition']!r}")
    if "stance_pct" not in entry:
        if "stance_fraction" not in entry:
            raise CsvFormatError(f"{path}:{line}: column stance_pct/stance_fraction: empty")
        entry["stance_pct"] = 100.0 * entry.pop("stance_fraction")
    entry.pop("stance_fraction", None)
    _check_meta_ranges(path, line, row, entry)
    return entry


def read_meta_csv(
    path: Path, conditions: list[str], reference: Path | None = None
) -> dict[str, dict[str, float]]:
    """Per condition: body_mass_kg, stride_time_s, stance_pct (from stance_pct or
    stance_fraction, one of them per row), optional walking_speed_m_s and stride_time_sd_s.
    One row for each of `conditions` (the columns of the curve file `reference`) and no others."""
    path = Path(path)
    curves = str(reference) if reference else "the curve files"
    with open_csv(path) as f:
        reader = csv_dict_rows(path, f)
        header = [h.strip() for h in reader.fieldnames or []]
        _check_unique(path, header)
        missing = [c for c in META_REQUIRED if c not in header]
        if not {"stance_pct", "stance_fraction"} & set(header):
            missing.append("stance_pct or stance_fraction")
        if missing:
            raise CsvFormatError(
                f"{path}:1: missing column(s) {', '.join(missing)}; header has {_shown(header)}"
            )
        table: dict[str, dict[str, float]] = {}
        first_line: dict[str, int] = {}
        for line, row in csv_records(path, reader):
            condition = row["condition"]
            if condition in first_line:
                raise CsvFormatError(
                    f"{path}:{line}: column condition: {condition!r} again (first on line "
                    f"{first_line[condition]}); give each subject or trial one row"
                )
            first_line[condition] = line
            if row.get("stance_pct") and row.get("stance_fraction"):
                raise CsvFormatError(
                    f"{path}:{line}: columns stance_pct and stance_fraction: both given "
                    f"({row['stance_pct']!r} and {row['stance_fraction']!r}); give one of them per row"
                )
            table[condition] = _meta_entry(path, line, row)
    known = set(conditions)
    unknown = [c for c in table if c not in known]
    if unknown:
        also = "".join(f"; also {c!r} on line {first_line[c]}" for c in unknown[1:])
        raise CsvFormatError(
            f"{path}:{first_line[unknown[0]]}: column condition: {unknown[0]!r} is not a column of "
            f"{curves} (columns: {_shown(conditions)}){also}; give rows only to those"
        )
    absent = [c for c in conditions if c not in table]
    if absent:
        raise CsvFormatError(
            f"{path}: column condition: no row for {_shown(absent)} (columns of the curve files)"
        )
    return table


def import_dataset(
    files: dict[str, Path],
    units: dict[str, str],
    meta_csv: Path,
    out: Path,
    name: str,
    source: str,
    licence: str,
) -> DatasetMeta:
    """Convert quantity CSVs (`files` keys: angle, moment and optionally grf, cop) into a
    dataset folder `out`; returns its validated metadata."""
    read = {q: read_quantity_csv(path, q, units[q]) for q, path in files.items()}
    reference = files["angle"]
    conditions = list(read["angle"][1])
    known = set(conditions)
    for q, (_, cols) in read.items():
        for c in conditions:
            if c not in cols:
                raise CsvFormatError(f"{files[q]}:1: missing column {c} (a column of {reference})")
        extra = [c for c in cols if c not in known]
        if extra:
            raise CsvFormatError(
                f"{files[q]}:1: column(s) {_shown(extra)} not in {reference}, whose columns name the "
                f"subjects or trials ({_shown(conditions)}); add them there or remove them here"
            )
    meta_rows = read_meta_csv(meta_csv, conditions, reference)
    tables = {}
    for c in conditions:
        tables[c] = {"gait_pct": read["angle"][0]}
        for q, (_, cols) in read.items():
            unit, values = cols[c]
            tables[c][QUANTITIES[q][0] or WRITTEN[(q, unit)]] = values * QUANTITIES[q][1][unit]
    return write_dataset(out, name, source, licence, tables, meta_rows, reference)


def write_dataset(
    out: Path,
    name: str,
    source: str,
    licence: str,
    tables: dict[str, dict[str, np.ndarray]],
    entries: dict[str, dict],
    reference: Path,
) -> DatasetMeta:
    """A dataset folder `out` (new or empty), written whole or not at all: per condition its
    columns (`tables`, gait_pct first) and its metadata (`entries`: ConditionMeta's fields but
    the file); `reference` is the input named when two conditions would share a file name."""
    names = _file_names(list(tables), reference)
    out = Path(out)
    if out.exists() and any(out.iterdir()):
        raise FileExistsError(f"--out {out}: exists and is not empty; choose a new folder")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.{uuid.uuid4().hex[:8]}.tmp")  # ours alone, so ours to remove
    tmp.mkdir()
    try:
        written = {}
        for c, table in tables.items():
            with (tmp / names[c]).open("w", newline="") as f:
                writer = csv.writer(f, lineterminator="\n")
                writer.writerow(list(table))
                writer.writerows([f"{v:.6g}" for v in row] for row in np.stack(list(table.values()), axis=1))
            written[c] = {"file": names[c], **entries[c]}
        masses = [e["body_mass_kg"] for e in written.values()]
        meta = {
            "name": name,
            "source": source,
            "licence": licence,
            "body_mass_kg": round(float(np.mean(masses)), 3),
            "conditions": written,
        }
        (tmp / META_FILE).write_text(
            "# Written by `ankle gait import` (format: docs/gait-datasets.md).\n"
            + yaml.safe_dump(meta, sort_keys=False)
        )
        validated = read_meta(tmp)
        if out.exists():
            out.rmdir()
        os.replace(tmp, out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)  # there only after a failure
    return validated
