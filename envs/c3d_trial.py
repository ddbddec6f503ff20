"""A C3D trial through ezc3d (the optional extra `c3d`): a lab model's output points and
the gait events, from the EVENT section or from the force plates.

Model outputs are points such as Plug-in Gait's `RAnkleAngles` and `RAnkleMoment` (a subject
prefix `Name:` is allowed); the sagittal component is X (component 0). Plug-in Gait states its
conventions: angles in degrees with dorsiflexion positive, internal moments with the
plantarflexor positive, in N mm/kg (the file's POINT:MOMENT_UNITS says `Nmm`, so whether it is
per kg is decided by the magnitude check of envs/gait_conventions.py). Samples that a C3D marks
invalid are NaN; a stride holding one is refused and counted.

Events: the EVENT section's `Foot Strike` / `Foot Off` with context `Right` / `Left` (or
labels such as `RHS`, `RTO`, `LHS`, `LTO`), times in s from the file's start. From the force
plates (`events="force-plates"`): a contact is the plate's vertical force at or above the
threshold, and it is this foot's when this ankle's median |moment| over the contact is at least
25 % of its peak (the other foot's contact falls in this foot's swing).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from configs.untrusted import open_regular
from envs.gait_conventions import Conventions
from envs.gait_events import CONTACT_THRESHOLD_N, GaitEvents, contacts_from_force
from envs.opensim_storage import LabFileError

MAX_C3D_BYTES = 500 * 1024 * 1024
EVENT_SOURCES = ("c3d", "force-plates")
SIDE_NAMES = {"r": ("right", "R"), "l": ("left", "L")}
SHORT_EVENTS = {
    "HS": "foot_strike",
    "FS": "foot_strike",
    "IC": "foot_strike",
    "TO": "foot_off",
    "FO": "foot_off",
}
MOMENT_UNIT_CHOICES = {"nmm": ("Nmm", "Nmm_per_kg"), "nm": ("Nm", "Nm_per_kg")}
OWN_CONTACT_SHARE = 0.25


def load_c3d(path: Path, force_plates: bool) -> Any:
    """The ezc3d object of a C3D file (size-checked), or one line saying how to install ezc3d."""
    path = Path(path)
    with open_regular(path, str(path), MAX_C3D_BYTES):  # a regular file within the limit (no FIFO)
        pass
    try:
        import ezc3d
    except ImportError:
        raise LabFileError(
            f"{path}: reading C3D needs ezc3d, the optional extra: pip install 'semi-active-ankle[c3d]'"
        ) from None
    try:
        return ezc3d.c3d(str(path), extract_forceplat_data=force_plates)
    except (RuntimeError, ValueError, IndexError) as err:
        raise LabFileError(f"{path}: not a readable C3D file ({str(err)[:120]})") from None


def _parameter(c3d: Any, group: str, name: str) -> Any:
    return c3d["parameters"].get(group, {}).get(name, {}).get("value")


def point_time_s(c3d: Any, path: Path) -> np.ndarray:
    """Each point frame's time from the file's start (the first frame may be past 0)."""
    rate = float(c3d["header"]["points"]["frame_rate"])
    if not rate > 0:
        raise LabFileError(f"{path}: POINT:RATE={rate:g}; it must be > 0 to time the point frames")
    first = int(c3d["header"]["points"]["first_frame"])
    return (first + np.arange(c3d["data"]["points"].shape[2])) / rate


def point(c3d: Any, path: Path, label: str, component: int) -> np.ndarray:
    """One component of a point by label (also `Subject:label`); NaN where invalid."""
    labels = [str(s).strip() for s in _parameter(c3d, "POINT", "LABELS") or []]
    matches = [k for k, s in enumerate(labels) if s == label or s.rpartition(":")[2] == label]
    if not matches:
        near = [s for s in labels if "ankle" in s.lower()] or labels
        raise LabFileError(
            f"{path}: no point {label!r} (the lab model's output); "
            f"points include {', '.join(near[:10]) or 'none'}"
        )
    return np.asarray(c3d["data"]["points"][component, matches[0], :], dtype=float)


def declared_conventions(c3d: Any, path: Path, conventions: Conventions) -> Conventions:
    """The user's conventions with the file's declared units where the user states none; a
    stated angle unit the file's POINT:ANGLE_UNITS contradicts is refused."""
    update = dict(conventions.__dict__)
    angle = (_parameter(c3d, "POINT", "ANGLE_UNITS") or [""])[0].strip().lower()
    if angle in ("deg", "rad") and conventions.angle_unit not in (None, angle):
        raise LabFileError(f"--angle-unit {conventions.angle_unit}: {path} says POINT:ANGLE_UNITS={angle}")
    if conventions.angle_unit is None and angle in ("deg", "rad"):
        update |= {"angle_unit": angle, "angle_unit_declared": True}
    moment = (_parameter(c3d, "POINT", "MOMENT_UNITS") or [""])[0].strip().lower().replace(".", "")
    if moment in MOMENT_UNIT_CHOICES:
        update["moment_units_declared"] = MOMENT_UNIT_CHOICES[moment]
    return Conventions(**update)


def section_events(c3d: Any, path: Path, side: str) -> GaitEvents:
    """This foot's events from the EVENT section (see module doc)."""
    labels = [str(s).strip() for s in _parameter(c3d, "EVENT", "LABELS") or []]
    contexts = [str(s).strip().lower() for s in _parameter(c3d, "EVENT", "CONTEXTS") or []]
    times = _parameter(c3d, "EVENT", "TIMES")
    if not labels or times is None:
        raise LabFileError(f"{path}: no EVENT section; use --c3d-events force-plates or give --events")
    times = np.asarray(times, dtype=float).reshape(2, -1)
    seconds = 60.0 * times[0] + times[1]
    name, letter = SIDE_NAMES[side]
    strikes, offs = [], []
    for k, label in enumerate(labels):
        context = contexts[k] if k < len(contexts) else ""
        key = label.lower()
        if context:
            kind = {"foot strike": "foot_strike", "foot off": "foot_off"}.get(key)
            mine = context == name
        else:  # Qualisys-style: RHS, LTO, ...
            kind = SHORT_EVENTS.get(label[1:].upper()) if len(label) >= 3 else None
            mine = label[:1].upper() == letter
        if kind and mine:
            (strikes if kind == "foot_strike" else offs).append(seconds[k])
    return GaitEvents(np.sort(strikes), np.sort(offs), f"{path.name}'s EVENT section")


def plate_contacts(
    c3d: Any, path: Path, threshold_N: float = CONTACT_THRESHOLD_N
) -> list[tuple[int, float, float]]:
    """(plate, strike s, off s) of every complete contact on every force plate."""
    plates = c3d["data"].get("platform") or []
    if not plates:
        raise LabFileError(f"{path}: no force plates (FORCE_PLATFORM:USED is 0)")
    rate = float(c3d["header"]["analogs"]["frame_rate"])
    start = float(c3d["header"]["points"]["first_frame"]) / float(c3d["header"]["points"]["frame_rate"])
    found = []
    for k, plate in enumerate(plates):
        fz = np.abs(np.asarray(plate["force"][2], dtype=float))
        t = start + np.arange(fz.size) / rate
        found += [
            (k, a, b) for a, b in contacts_from_force(t, fz, threshold_N) if a is not None and b is not None
        ]
    return sorted(found, key=lambda x: x[1])


def plate_events(
    c3d: Any, path: Path, time_s: np.ndarray, moment: np.ndarray, threshold_N: float
) -> GaitEvents:
    """This foot's events from the plates whose contacts its moment claims (see module doc)."""
    peak = float(np.nanmax(np.abs(moment)))
    strikes, offs = [], []
    for _, a, b in plate_contacts(c3d, path, threshold_N):
        inside = (time_s >= a) & (time_s <= b)
        if inside.any() and np.nanmedian(np.abs(moment[inside])) >= OWN_CONTACT_SHARE * peak:
            strikes.append(a)
            offs.append(b)
    return GaitEvents(np.array(strikes), np.array(offs), f"{path.name}'s force plates >= {threshold_N:g} N")
