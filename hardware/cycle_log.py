"""The deploy's cycle log: one CSV row per cycle, written after the command is out, from typed
values (the cycle's state never lives in the row's text). Flushed every `flush_every` rows,
so a crash loses at most those, and fsynced on close. An earlier run's log at the same path is
kept (renamed with its time), never overwritten. The log is a context manager: whoever opens
it closes it, on every path."""

from __future__ import annotations

import csv
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hardware.framed import SensorFrame
from hardware.sensor_stream import channels_of
from sensing.magnetometer import CHANNEL_NAMES
from sensing.pipeline import SensingResult

RAW_COLUMNS = tuple(f"{module}_{c}" for module in ("rear", "fore") for c in CHANNEL_NAMES)
SENSED_COLUMNS = (
    "force_rear_N",
    "force_fore_N",
    "stance",
    "ankle_deg",
    "ankle_vel_deg_s",
    "observation",
    "rezero",
    "reference_shift_uT",  # re-zeroing in swing on this frame; max |reference - tare's|
)
LOG_COLUMNS = (
    "time_s",
    "cycle",
    "frame_time_ms",
    "frame_seq",
    *RAW_COLUMNS,
    *SENSED_COLUMNS,
    "requested_servo_deg",
    "command_servo_deg",
    "command_valve_deg",
    "sent",
    "in_safe",
    "events",
)


@dataclass(frozen=True)
class Sensed:
    """What a fresh frame's sensing gave, for the log and the views: the pipeline's result,
    the encoder's velocity, the observation the controller saw (None: the frame was not
    trusted, so it never reached the controller) and how far re-zeroing has moved the
    reference from the tare's (None: no tare)."""

    result: SensingResult
    ankle_deg: float
    velocity_deg_s: float
    observation: np.ndarray | None
    reference_shift_uT: float | None

    def fields(self) -> list:
        """The log's SENSED_COLUMNS."""
        r = self.result
        return [
            r.force_rear_N,
            r.force_fore_N,
            r.stance.label,
            self.ankle_deg,
            self.velocity_deg_s,
            "" if self.observation is None else " ".join(f"{v:.5g}" for v in self.observation),
            int(r.rezeroed),
            "" if self.reference_shift_uT is None else f"{self.reference_shift_uT:.2f}",
        ]


@dataclass(frozen=True)
class CycleRecord:
    """One cycle as it happened: the loop time, the frame (None: a tick or the stop), what was
    sensed, asked, commanded and written."""

    time_s: float
    cycle: int | None  # None: the stop's row
    frame: SensorFrame | None
    frame_seq: int | None
    sensed: Sensed | None
    requested_servo_deg: float | None
    command_servo_deg: float
    command_valve_deg: float
    sent: bool
    in_safe: bool
    events: list[str]


def keep_previous(path: Path) -> Path | None:
    """Move an earlier run's file at `path` aside, named by its modification time (and its
    tare record with it), so a new run never overwrites collected data; returns the new name."""
    if not path.exists():
        return None
    stamp = time.strftime("%Y%m%dT%H%M%S", time.localtime(path.stat().st_mtime))
    kept = path.with_name(f"{path.stem}.{stamp}{path.suffix}")
    n = 1
    while kept.exists():
        kept, n = path.with_name(f"{path.stem}.{stamp}-{n}{path.suffix}"), n + 1
    os.replace(path, kept)
    tare = tare_record_path(path)
    if tare.exists():
        os.replace(tare, tare_record_path(kept))
    return kept


def tare_record_path(log_path: Path) -> Path:
    """Where a deploy's start-up tare is recorded: beside its log."""
    return log_path.with_name(log_path.name + ".tare.json")


class CycleLog:
    """Every cycle as a CSV row (LOG_COLUMNS: *_servo_deg are servo degrees, -60..60,
    command_valve_deg the valve adjustment they give, 0..270; `events` holds "kind: detail"
    entries separated by ";"). An earlier log at the path is kept (`previous`)."""

    def __init__(self, path: Path, flush_every: int) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.previous = keep_previous(self.path)
        self.file = self.path.open("w", newline="")
        try:
            self.writer = csv.writer(self.file)
            self.writer.writerow(LOG_COLUMNS)
        except BaseException:
            self.file.close()
            raise
        self.flush_every = flush_every
        self.rows = 0

    def __enter__(self) -> CycleLog:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def write(self, row: list) -> None:
        self.writer.writerow(row)
        self.rows += 1
        if self.rows % self.flush_every == 0:
            self.file.flush()

    def record(self, r: CycleRecord) -> None:
        """One cycle's row, formatted here and nowhere else."""
        raw = channels_of(r.frame).tolist() if r.frame is not None else [""] * len(RAW_COLUMNS)
        sensed = r.sensed.fields() if r.sensed is not None else [""] * len(SENSED_COLUMNS)
        requested = r.requested_servo_deg
        self.write(
            [
                f"{r.time_s:.6f}",
                "" if r.cycle is None else r.cycle,
                r.frame.time_ms if r.frame is not None else "",
                "" if r.frame_seq is None else r.frame_seq,
                *raw,
                *sensed,
                "" if requested is None else f"{requested:.4f}",
                f"{r.command_servo_deg:.4f}",
                f"{r.command_valve_deg:.3f}",
                int(r.sent),
                int(r.in_safe),
                ";".join(r.events),
            ]
        )

    def close(self) -> None:
        if self.file.closed:
            return
        self.file.flush()
        os.fsync(self.file.fileno())
        self.file.close()
