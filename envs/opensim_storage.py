"""OpenSim Storage files (`.mot`, `.sto`) and the body mass of an OpenSim model (`.osim`).

A Storage file is a header (a name line, `key=value` lines such as `version`, `nRows`,
`nColumns`, `inDegrees`, free text) closed by `endheader`, then a line of column labels (tab
separated; the first is `time`) and one whitespace-separated row of numbers per time. The old
SIMM motion header (`datacolumns N`, `datarows N`, `range a b`) is read too. Inverse
kinematics writes angles in degrees when `inDegrees=yes`; inverse dynamics writes each
coordinate's generalised force (`<coordinate>_moment`, N m) in the coordinate's positive
direction. Every problem is one line naming the file, the line and the column.
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from configs.untrusted import read_text

MAX_FILE_BYTES = 100 * 1024 * 1024  # 10 minutes of 19 columns at 1 kHz; more is not one trial
MAX_COLUMNS = 10_000
MAX_MODEL_BYTES = 50 * 1024 * 1024


class LabFileError(ValueError):
    """A lab file (Storage, model, C3D, events) is malformed or contradicts a convention; the
    message names the file and what is wrong in one line."""


@dataclass(frozen=True)
class Storage:
    """One Storage file: its header's name and `inDegrees` (None where it says nothing), and
    its columns by label (`time` among them, strictly increasing)."""

    path: Path
    name: str
    in_degrees: bool | None
    columns: dict[str, np.ndarray]

    @property
    def time_s(self) -> np.ndarray:
        return self.columns["time"]

    def column(self, label: str, what: str) -> np.ndarray:
        """The column `label`, or one line naming it, `what` it is for, and the labels there are."""
        if label not in self.columns:
            near = [c for c in self.columns if c.split("_")[0] == label.split("_")[0]] or list(self.columns)
            raise LabFileError(
                f"{self.path}: no column {label!r} ({what}); columns include {', '.join(near[:12])}"
            )
        return self.columns[label]


def _text(path: Path, limit: int) -> str:
    """A lab file's text, read as every file a user brings is (configs/untrusted.py: a regular
    file, at most `limit` bytes, UTF-8); a spreadsheet's byte-order mark is dropped."""
    return read_text(Path(path), str(path), limit).removeprefix("\ufeff")


def _header_flag(path: Path, line: int, value: str) -> bool:
    flag = value.strip().lower()
    if flag not in ("yes", "no", "true", "false"):
        raise LabFileError(f"{path}:{line}: inDegrees={value.strip()!r}; allowed: yes, no")
    return flag in ("yes", "true")


def read_storage(path: Path) -> Storage:
    """A `.mot` / `.sto` file, checked line by line (see module doc)."""
    path = Path(path)
    lines = _text(path, MAX_FILE_BYTES).splitlines()
    try:
        end = next(k for k, line in enumerate(lines) if line.strip().lower() == "endheader")
    except StopIteration:
        raise LabFileError(f"{path}: no 'endheader' line; not an OpenSim Storage file") from None
    name = lines[0].strip() if end > 0 else path.stem
    in_degrees, declared = _header(path, lines[:end])
    label_line = end + 1
    while label_line < len(lines) and not lines[label_line].strip():
        label_line += 1
    if label_line >= len(lines):
        raise LabFileError(f"{path}: no column labels after 'endheader'")
    labels = _labels(path, label_line + 1, lines[label_line])
    data = _rows(path, lines, label_line + 1, labels)
    for key, count in (("nRows", len(data)), ("nColumns", len(labels))):
        if key in declared and declared[key][1] != str(count):
            line, value = declared[key]
            raise LabFileError(f"{path}:{line}: {key}={value} but the file has {count}")
    time = data[:, 0]
    back = np.flatnonzero(np.diff(time) <= 0)
    if back.size:
        k = int(back[0]) + 1
        raise LabFileError(
            f"{path}: column time: {time[k]:g} s after {time[k - 1]:g} s (data row {k + 1}); "
            "time must increase strictly"
        )
    return Storage(path, name, in_degrees, {label: data[:, j] for j, label in enumerate(labels)})


def _header(path: Path, header: list[str]) -> tuple[bool | None, dict[str, tuple[int, str]]]:
    """`inDegrees` (None if absent) and the declared row and column counts with their lines."""
    in_degrees, declared = None, {}
    for k, line in enumerate(header, start=1):
        key, sep, value = line.strip().partition("=")
        words = line.split()
        if sep and key.strip() == "inDegrees":
            in_degrees = _header_flag(path, k, value)
        elif sep and key.strip() in ("nRows", "nColumns"):
            declared[key.strip()] = (k, value.strip())
        elif len(words) == 2 and words[0] in ("datarows", "datacolumns"):
            declared["nRows" if words[0] == "datarows" else "nColumns"] = (k, words[1])
    return in_degrees, declared


def _labels(path: Path, line: int, raw: str) -> list[str]:
    """The column labels (tab separated, else by whitespace): `time` first, none twice."""
    raw = raw.strip()
    labels = [c.strip() for c in (raw.split("\t") if "\t" in raw else raw.split())]
    if len(labels) > MAX_COLUMNS:
        raise LabFileError(f"{path}:{line}: {len(labels)} columns, more than {MAX_COLUMNS}")
    if labels[0].lower() != "time":
        raise LabFileError(f"{path}:{line}: first column {labels[0]!r}, expected 'time'")
    labels[0] = "time"
    seen: dict[str, int] = {}
    for j, label in enumerate(labels, start=1):
        if label in seen:
            raise LabFileError(f"{path}:{line}: column {label!r} is both column {seen[label]} and {j}")
        seen[label] = j
    return labels


def _rows(path: Path, lines: list[str], first: int, labels: list[str]) -> np.ndarray:
    """The data rows from line index `first` on, each a finite number per label (blank lines
    skipped), filled into one preallocated array: no lists of floats."""
    data = np.empty((len(lines) - first, len(labels)))
    n = 0
    for k in range(first, len(lines)):
        cells = lines[k].split()
        if not cells:
            continue
        if len(cells) != len(labels):
            raise LabFileError(f"{path}:{k + 1}: {len(cells)} values, the labels name {len(labels)} columns")
        for j, (label, cell) in enumerate(zip(labels, cells)):
            try:
                value = float(cell)
            except ValueError:
                raise LabFileError(f"{path}:{k + 1}: column {label}: {cell[:40]!r} is not a number") from None
            if not math.isfinite(value):
                raise LabFileError(f"{path}:{k + 1}: column {label}: {cell!r} is not finite")
            data[n, j] = value
        n += 1
    if n < 2:
        raise LabFileError(f"{path}: {n} data rows; a trial needs at least 2")
    return data[:n]


def model_mass_kg(path: Path) -> float:
    """The body mass of an OpenSim model: the sum of its bodies' `<mass>`. A file declaring a
    DOCTYPE or entities is refused (nothing a user loads may expand without bound)."""
    path = Path(path)
    text = _text(path, MAX_MODEL_BYTES)
    if re.search(r"<!(DOCTYPE|ENTITY)", text):
        raise LabFileError(f"{path}: declares a DOCTYPE or ENTITY; an OpenSim model has none")
    try:
        root = ET.fromstring(text)
    except ET.ParseError as err:
        raise LabFileError(f"{path}: not valid XML ({err})") from None
    masses = []
    for body in root.iter("Body"):
        cell = body.find("mass")
        if cell is None:
            continue
        try:
            masses.append(float(cell.text or ""))
        except ValueError:
            raise LabFileError(
                f"{path}: body {body.get('name')!r}: mass {cell.text!r} is not a number"
            ) from None
    total = float(np.sum(masses))
    if not masses or not math.isfinite(total) or total <= 0.0:
        raise LabFileError(f"{path}: no <Body> with a positive <mass>; give --body-mass-kg")
    return total
