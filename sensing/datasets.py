"""Labelled magnetometer datasets: protocol generators, the project's CSV format, eFlesh reader.

On-disk format (one module per file): a CSV with the header
`time_s,force_N,m1_x_uT,m1_y_uT,m1_z_uT,...,m5_z_uT` and one row per sample. An optional
`session` column (integer) marks recording sessions for per-session baseline subtraction.

Every dataset also keeps, for each sample, the `MAX_HISTORY` frames before it in its
recording's frame stream (`Dataset.previous_uT`, nearest first), for recipes with a history
window. In the project's CSV the rows are the stream; an eFlesh recording's stream also holds
the frames whose label is missing, so a sample's previous frame is the sensor's previous frame.
Before a stream's first frame the first frame repeats (as a pipeline fills its window at
start-up).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sensing.magnetometer import CHANNEL_NAMES, CHANNELS_PER_MODULE, FootSensor
from sensing.sensing_config import MAX_HISTORY, FootSensingConfig
from sensing.tables import CsvFormatError, csv_rows, read_numeric_csv

HEADER = ["time_s", "force_N", *CHANNEL_NAMES]
EFLESH_DIR = Path(__file__).resolve().parent / "data" / "eflesh" / "normal_force"


class DatasetError(CsvFormatError):
    """A dataset file is malformed; the message names the file, line and reason."""


@dataclass
class Dataset:
    """Samples of one module: time (s), reference force, 15 field channels (uT)."""

    time_s: np.ndarray
    force_N: np.ndarray
    channels_uT: np.ndarray
    session: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    force_unit: str = "N"
    previous_uT: np.ndarray = field(default_factory=lambda: np.zeros((0, MAX_HISTORY, 0)))

    def __post_init__(self) -> None:
        if self.session.size == 0:
            self.session = np.zeros(self.time_s.size, dtype=int)
        if self.previous_uT.shape[0] == 0:  # the rows are the stream, one per session
            self.previous_uT = previous_frames(self.channels_uT, MAX_HISTORY, self.session)

    def __len__(self) -> int:
        return int(self.time_s.size)

    @staticmethod
    def concatenate(parts: list[Dataset]) -> Dataset:
        """Join datasets; each part becomes its own session."""
        return Dataset(
            np.concatenate([p.time_s for p in parts]),
            np.concatenate([p.force_N for p in parts]),
            np.concatenate([p.channels_uT for p in parts]),
            np.concatenate([p.session + 1000 * k for k, p in enumerate(parts)]),
            parts[0].force_unit,
            np.concatenate([p.previous_uT for p in parts]),
        )


def previous_frames(frames_uT: np.ndarray, depth: int, session: np.ndarray | None = None) -> np.ndarray:
    """(T, depth, C): for each frame of a stream (T, C), the `depth` frames before it, nearest
    first; before the first frame of the stream (of its session, if given) the first repeats."""
    frames = np.asarray(frames_uT, dtype=float)
    n = frames.shape[0]
    first = np.zeros(n, dtype=np.int64)
    if session is not None and n:
        starts = np.flatnonzero(np.r_[True, session[1:] != session[:-1]])
        first = starts[np.searchsorted(starts, np.arange(n), side="right") - 1]
    rows = np.arange(n)[:, None] - np.arange(1, depth + 1)[None, :]
    return frames[np.maximum(rows, first[:, None])]


# ---- protocols --------------------------------------------------------------------------


def instron_force_profile(
    step_N: float = 25.0, max_N: float = 700.0, samples_per_level: int = 200, rate_hz: float = 100.0
) -> np.ndarray:
    """The paper's Instron sequence: hold each level (0, 25, ... 700 N) for ~200 samples,
    with a short ramp between levels."""
    levels = np.arange(0.0, max_N + 1e-9, step_N)
    ramp = max(2, int(0.1 * rate_hz))
    parts = []
    for k, level in enumerate(levels):
        if k:
            parts.append(np.linspace(levels[k - 1], level, ramp + 2)[1:-1])
        parts.append(np.full(samples_per_level, level))
    return np.concatenate(parts)


def cyclic_force_profile(
    peak_N: float = 470.0, cycles: int = 3, period_s: float = 20.0, rate_hz: float = 100.0
) -> np.ndarray:
    """Independent cyclic test: smooth load and unload to ~470 N (paper Fig. 5b)."""
    t = np.arange(int(cycles * period_s * rate_hz)) / rate_hz
    return peak_N * 0.5 * (1.0 - np.cos(2.0 * np.pi * t / period_s))


def synthesize(forces_N: np.ndarray, cfg: FootSensingConfig, rate_hz: float, seed: int) -> np.ndarray:
    """Raw channels (T, n_modules * 15) for force histories (T, n_modules), one session:
    offsets and the temperature path are drawn once, hysteresis and drift run through it."""
    forces = np.asarray(forces_N, dtype=float)
    if forces.ndim == 1:
        forces = forces[:, None]
    return FootSensor(cfg).read(forces, rate_hz, np.random.default_rng(seed))


# ---- CSV format -------------------------------------------------------------------------


def write_csv(ds: Dataset, path: Path) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(HEADER + ["session"])
        for t, force, ch, s in zip(ds.time_s, ds.force_N, ds.channels_uT, ds.session):
            writer.writerow([f"{t:.4f}", f"{force:.3f}", *(f"{v:.3f}" for v in ch), int(s)])


def read_csv(path: Path) -> Dataset:
    """Read the project's format; any problem names the file, line and reason."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: file not found")
    with path.open(newline="") as f:
        reader = csv_rows(path, f)
        header = next(reader, None)
        if header is None:
            raise DatasetError(f"{path}:1: empty file")
        header = [h.strip() for h in header]
        if "force_N" not in header:
            raise DatasetError(f"{path}:1: no force_N column: the file has no labels")
        channels = [h for h in header if h.startswith("m") and h.endswith("_uT")]
        if channels != CHANNEL_NAMES:
            raise DatasetError(
                f"{path}:1: {len(channels)} field channels, expected {CHANNELS_PER_MODULE} "
                f"named m1_x_uT..m5_z_uT"
            )
    try:
        table = read_numeric_csv(path, ["time_s", "force_N", *CHANNEL_NAMES], optional=("session",))
    except CsvFormatError as exc:
        raise DatasetError(str(exc)) from None
    channels_uT = np.column_stack([table[c] for c in CHANNEL_NAMES])
    session = np.asarray(table.get("session", np.zeros(len(table["time_s"]))), dtype=int)
    return Dataset(np.asarray(table["time_s"]), np.asarray(table["force_N"]), channels_uT, session)


def read_eflesh(folder: Path) -> Dataset:
    """An eFlesh normal-force recording (headerless sensor.csv + states.csv, see the data's
    README): each sensor row takes the label of the state row nearest in time; rows whose
    state has force -1 (no reading) are dropped. Force stays in the file's unit."""
    folder = Path(folder)
    sensor = _read_headerless(folder / "sensor.csv", 16, min_rows=1)
    states = _read_headerless(folder / "states.csv", 5, min_rows=2)  # labels lie between states
    sensor = sensor[np.argsort(sensor[:, 0], kind="stable")]  # the stream in time order
    order = np.argsort(states[:, 0])
    t_state, force = states[order, 0], states[order, 4]
    k = np.clip(np.searchsorted(t_state, sensor[:, 0]), 1, len(t_state) - 1)
    nearest = np.where(np.abs(t_state[k - 1] - sensor[:, 0]) <= np.abs(t_state[k] - sensor[:, 0]), k - 1, k)
    label = force[nearest]
    keep = label != -1
    if not keep.any():
        states_csv = folder / "states.csv"
        raise DatasetError(f"{states_csv}: every sensor row's nearest state has force -1 (unlabelled)")
    t = sensor[keep, 0]
    previous = previous_frames(sensor[:, 1:], MAX_HISTORY)[keep]  # the sensor's own stream
    return Dataset(t - t[0], label[keep], sensor[keep, 1:], force_unit="eFlesh units", previous_uT=previous)


def _read_headerless(path: Path, n_cols: int, min_rows: int) -> np.ndarray:
    if not path.is_file():
        raise DatasetError(f"{path}: file not found")
    rows = []
    with path.open(newline="") as f:
        for line_no, row in enumerate(csv_rows(path, f), start=1):
            if len(row) != n_cols:
                raise DatasetError(f"{path}:{line_no}: {len(row)} cells, expected {n_cols}")
            try:
                rows.append([float(v) for v in row])
            except ValueError:
                raise DatasetError(f"{path}:{line_no}: non-numeric cell") from None
    arr = np.asarray(rows)
    if len(arr) < min_rows:
        raise DatasetError(f"{path}: {len(arr)} rows, a recording needs at least {min_rows}")
    if not np.all(np.isfinite(arr)):
        raise DatasetError(f"{path}: NaN or infinite value")
    return arr


def eflesh_recordings() -> list[Path]:
    return sorted(p for p in EFLESH_DIR.iterdir() if p.is_dir())


def load(path: Path) -> Dataset:
    """A dataset by path: a folder is an eFlesh recording, a file is the project's CSV."""
    path = Path(path)
    return read_eflesh(path) if path.is_dir() else read_csv(path)
