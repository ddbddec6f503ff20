"""Gait events of one foot and the strides they cut a trial into.

Events come from a lab's own marking (an events file, a list, a C3D's EVENT section) or from
the vertical ground reaction force: a contact is the force at or above a threshold (20 N by
default) for at least 50 ms, its foot strike and foot off the threshold crossings, linearly
interpolated between samples. A stride runs from one foot strike to the next of the same foot
with exactly one foot off between them; it is normalised to 101 points (0..100 % of the
cycle) by linear interpolation in time. A stride whose events are missing or out of order, that
the recorded curves do not cover (or cover with fewer than 20 samples or with invalid ones), or
whose timing the dataset format cannot hold is refused, and the refusal is counted with its
reason.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from envs.gait_dataset import PCT_GRID, ConditionMeta
from envs.gait_import import csv_records
from envs.opensim_storage import LabFileError
from sensing.tables import csv_dict_rows, open_csv

CONTACT_THRESHOLD_N = 20.0
MIN_CONTACT_S = 0.05
MIN_SAMPLES_PER_STRIDE = 20  # fewer and 101 points would only repeat a coarse curve
EVENT_NAMES = {
    "foot_strike": "foot_strike",
    "foot strike": "foot_strike",
    "heel_strike": "foot_strike",
    "hs": "foot_strike",
    "fs": "foot_strike",
    "foot_off": "foot_off",
    "foot off": "foot_off",
    "toe_off": "foot_off",
    "to": "foot_off",
    "fo": "foot_off",
}


@dataclass(frozen=True)
class GaitEvents:
    """One foot's foot strikes and foot offs (s, each sorted) and where they come from."""

    foot_strikes_s: np.ndarray
    foot_offs_s: np.ndarray
    source: str


@dataclass(frozen=True)
class Stride:
    """One accepted stride: its start (s), duration, stance % and curves on PCT_GRID."""

    start_s: float
    duration_s: float
    stance_pct: float
    curves: dict[str, np.ndarray]


@dataclass
class StrideCut:
    """The strides of a trial and the refused ones as (start s, reason)."""

    strides: list[Stride] = field(default_factory=list)
    refused: list[tuple[float, str]] = field(default_factory=list)

    def refusal_summary(self) -> str:
        """One line: how many were refused and why (the first reasons)."""
        reasons = "; ".join(f"{t:.3f} s: {why}" for t, why in self.refused[:3])
        more = f"; and {len(self.refused) - 3} more" if len(self.refused) > 3 else ""
        return f"{len(self.refused)} stride(s) refused ({reasons}{more})"


def contacts_from_force(
    time_s: np.ndarray,
    force_N: np.ndarray,
    threshold_N: float = CONTACT_THRESHOLD_N,
    min_contact_s: float = MIN_CONTACT_S,
) -> list[tuple[float | None, float | None]]:
    """(strike, off) of each contact; None where the trial starts or ends loaded."""
    loaded = np.asarray(force_N) >= threshold_N
    edges = np.flatnonzero(np.diff(loaded.astype(np.int8)))

    def crossing(k: int) -> float:  # between samples k and k + 1
        f0, f1 = force_N[k], force_N[k + 1]
        w = (threshold_N - f0) / (f1 - f0) if f1 != f0 else 0.0
        return float(time_s[k] + w * (time_s[k + 1] - time_s[k]))

    contacts: list[tuple[float | None, float | None]] = []
    start: float | None = None  # None while loaded from the first sample on
    for k in edges:
        if loaded[k]:  # falling edge: a foot off
            contacts.append((start, crossing(int(k))))
        else:
            start = crossing(int(k))
    if loaded[-1]:
        contacts.append((start if edges.size else None, None))
    return [(a, b) for a, b in contacts if a is None or b is None or b - a >= min_contact_s]


def events_from_force(
    time_s: np.ndarray, force_N: np.ndarray, label: str, threshold_N: float = CONTACT_THRESHOLD_N
) -> GaitEvents:
    """A foot's events from its vertical force (`label` names the signal for messages)."""
    contacts = contacts_from_force(time_s, force_N, threshold_N)
    strikes = [a for a, _ in contacts if a is not None]
    offs = [b for _, b in contacts if b is not None]
    return GaitEvents(np.array(strikes), np.array(offs), f"{label} >= {threshold_N:g} N")


def _times(text: str, option: str) -> np.ndarray:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise LabFileError(f"{option} {text[:60]!r}: give times in s separated by commas") from None
    if not all(np.isfinite(values)):
        raise LabFileError(f"{option} {text[:60]!r}: times must be finite")
    return np.array(values)


def events_from_lists(strikes: str, offs: str) -> GaitEvents:
    """Events given on the command line (`--foot-strikes 0.62,1.85 --foot-offs 1.41`)."""
    return GaitEvents(
        np.sort(_times(strikes, "--foot-strikes")), np.sort(_times(offs, "--foot-offs")), "the event lists"
    )


def events_from_csv(path: Path, side: str) -> GaitEvents:
    """An events CSV: columns time_s, event (foot_strike | foot_off, or Foot Strike, HS, TO,
    ...) and optionally side (r | l | right | left: rows of the other side are skipped)."""
    path = Path(path)
    strikes, offs = [], []
    with open_csv(path) as f:
        reader = csv_dict_rows(path, f)  # a malformed row names the file and line
        header = [h.strip() for h in reader.fieldnames or []]
        missing = [c for c in ("time_s", "event") if c not in header]
        if missing:
            raise LabFileError(
                f"{path}:1: missing column(s) {', '.join(missing)}; header has {', '.join(header)}"
            )
        for line, row in csv_records(path, reader):
            if "side" in row and row["side"] and row["side"].lower()[:1] not in ("r", "l"):
                raise LabFileError(f"{path}:{line}: column side: {row['side']!r}; allowed: r, l, right, left")
            if row.get("side") and row["side"].lower()[:1] != side:
                continue
            kind = EVENT_NAMES.get(row["event"].lower())
            if kind is None:
                raise LabFileError(
                    f"{path}:{line}: column event: {row['event'][:40]!r}; allowed: foot_strike, foot_off"
                )
            try:
                t = float(row["time_s"])
            except ValueError:
                raise LabFileError(
                    f"{path}:{line}: column time_s: {row['time_s'][:40]!r} is not a number"
                ) from None
            if not np.isfinite(t):
                raise LabFileError(f"{path}:{line}: column time_s: {row['time_s']!r} is not finite")
            (strikes if kind == "foot_strike" else offs).append(t)
    return GaitEvents(np.sort(strikes), np.sort(offs), str(path))


def _timing_refusal(duration_s: float, stance_pct: float) -> str | None:
    """Why the dataset format (ConditionMeta) cannot hold this timing, or None."""
    try:
        ConditionMeta(file="stride.csv", stride_time_s=duration_s, stance_pct=stance_pct)
    except ValidationError as err:
        first = err.errors()[0]
        return f"{first['loc'][0]} {float(first['input']):.3g}: {first['msg']}"
    return None


def cut_strides(
    events: GaitEvents,
    time_s: np.ndarray,
    signals: dict[str, np.ndarray],
    covered_s: tuple[float, float] | None = None,
) -> StrideCut:
    """Every stride between consecutive foot strikes, normalised (see module doc); the curves
    are `signals` (sampled at `time_s`) at 101 points of each stride. `covered_s`: the span
    every recording of the trial covers (default: `time_s`'s)."""
    cut = StrideCut()
    strikes, offs = events.foot_strikes_s, events.foot_offs_s
    t0, t1 = covered_s or (float(time_s[0]), float(time_s[-1]))
    for a, b in zip(strikes[:-1], strikes[1:]):
        a, b = float(a), float(b)
        inside = offs[(offs > a) & (offs < b)]
        if b <= a:
            cut.refused.append((a, f"foot strike at {b:.3f} s does not follow the one at {a:.3f} s"))
        elif inside.size != 1:
            what = "no foot off" if inside.size == 0 else f"{inside.size} foot offs"
            cut.refused.append((a, f"{what} between the foot strikes at {a:.3f} and {b:.3f} s"))
        elif a < t0 or b > t1:
            cut.refused.append((a, f"{a:.3f}..{b:.3f} s is not inside the recordings' {t0:.3f}..{t1:.3f} s"))
        elif np.count_nonzero((time_s >= a) & (time_s <= b)) < MIN_SAMPLES_PER_STRIDE:
            cut.refused.append(
                (a, f"fewer than {MIN_SAMPLES_PER_STRIDE} samples between {a:.3f} and {b:.3f} s")
            )
        else:
            duration = b - a
            stance = 100.0 * (float(inside[0]) - a) / duration
            refusal = _timing_refusal(duration, stance)
            if refusal:
                cut.refused.append((a, refusal))
                continue
            at = a + PCT_GRID / 100.0 * duration
            span = (time_s >= a) & (time_s <= b)
            gaps = [k for k, v in signals.items() if not np.all(np.isfinite(v[span]))]
            if gaps:
                cut.refused.append((a, f"{gaps[0]} has invalid (NaN) samples between {a:.3f} and {b:.3f} s"))
                continue
            curves = {k: np.interp(at, time_s, v) for k, v in signals.items()}
            cut.strides.append(Stride(a, duration, stance, curves))
    return cut
