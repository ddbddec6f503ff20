"""A lab's own trials (OpenSim results, C3D model outputs) into the gait dataset format.

A trial is one side's raw ankle angle and moment over time, that foot's events, the subject's
body mass and the conventions the user states (`LabTrial`). Its strides are cut at the events
(envs/gait_events.py), its conventions resolved and checked on every stride
(envs/gait_conventions.py), and its curves brought to the format: angle in degrees,
dorsiflexion positive; internal plantarflexor moment in N m/kg; the vertical force in body
weights when the trial has this foot's force. Each trial gives one condition per stride
(`keep="each"`) or one of the strides' mean and SD (`keep="mean"`); the condition records its
subject, trial and the subject's mass. A trial whose strides were all refused stops the import
with the count and the first reasons; refusals beside accepted strides are reported.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from envs.gait_conventions import Conventions, check_side, resolve
from envs.gait_dataset import GRAVITY_M_S2, PCT_GRID, DatasetMeta
from envs.gait_events import (
    CONTACT_THRESHOLD_N,
    GaitEvents,
    Stride,
    StrideCut,
    cut_strides,
    events_from_csv,
    events_from_force,
    events_from_lists,
)
from envs.gait_import import write_dataset
from envs.opensim_storage import LabFileError, Storage, model_mass_kg, read_storage

KEEP = ("each", "mean")
SIDES = ("r", "l")


@dataclass(frozen=True)
class LabTrial:
    """One side of one trial: raw curves in the file's units and signs, sampled at `time_s`;
    this foot's events; its vertical force (time, N) if recorded; who walked it."""

    label: str
    side: str
    time_s: np.ndarray
    angle: np.ndarray
    moment: np.ndarray
    events: GaitEvents
    body_mass_kg: float
    conventions: Conventions
    force: tuple[np.ndarray, np.ndarray] | None = None
    subject: str = "S01"
    trial: str = "trial1"


@dataclass(frozen=True)
class TrialResult:
    """A trial's accepted strides in the format's units, the refusals, and the decisions."""

    trial: LabTrial
    strides: list[Stride]
    cut: StrideCut
    notes: tuple[str, ...]


def body_mass(model: Path | None, mass_kg: float | None) -> float:
    """The subject's mass from `--body-mass-kg` or from the model's bodies (one of them)."""
    if (model is None) == (mass_kg is None):
        raise LabFileError("body mass: give one of --model (an OpenSim .osim) and --body-mass-kg")
    return float(mass_kg) if mass_kg is not None else model_mass_kg(model)


def vertical_force_columns(grf: Storage) -> list[str]:
    """The vertical force columns of an OpenSim GRF file (y is up: `..._vy`)."""
    return [c for c in grf.columns if c.endswith("_vy")]


def choose_events(
    side: str,
    events_csv: Path | None = None,
    strikes: str | None = None,
    offs: str | None = None,
) -> GaitEvents | None:
    """Events the user gives (a CSV, or the two lists), or None (then the force decides)."""
    if events_csv is not None and (strikes or offs):
        raise LabFileError("events: give --events or --foot-strikes/--foot-offs, not both")
    if events_csv is not None:
        return events_from_csv(events_csv, side)
    if strikes or offs:
        if not (strikes and offs):
            raise LabFileError("events: --foot-strikes and --foot-offs go together")
        return events_from_lists(strikes, offs)
    return None


def opensim_trial(
    ik: Path,
    id_: Path,
    side: str,
    body_mass_kg: float,
    conventions: Conventions,
    grf: Path | None = None,
    grf_column: str | None = None,
    events: GaitEvents | None = None,
    threshold_N: float = CONTACT_THRESHOLD_N,
    subject: str = "S01",
    trial: str | None = None,
) -> LabTrial:
    """One side of an OpenSim trial: `ankle_angle_<side>` from the IK file, its `_moment` from
    the ID file (resampled to the IK's times), events given or from the GRF's vertical force
    (the column stated, or the one vertical column whose contacts this ankle's moment fits)."""
    if side not in SIDES:
        raise LabFileError(f"--side {side!r}: allowed: r, l")
    kin, dyn = read_storage(ik), read_storage(id_)
    angle = kin.column(f"ankle_angle_{side}", "the ankle angle")
    moment_raw = dyn.column(f"ankle_angle_{side}_moment", "the ankle moment")
    t = kin.time_s
    lo, hi = max(t[0], dyn.time_s[0]), min(t[-1], dyn.time_s[-1])
    if hi - lo <= 0:
        raise LabFileError(f"{id_}: times {dyn.time_s[0]:g}..{dyn.time_s[-1]:g} s do not overlap {ik}'s")
    keep = (t >= lo - 1e-6) & (t <= hi + 1e-6)
    t, angle = t[keep], angle[keep]
    moment = np.interp(t, dyn.time_s, moment_raw)
    if kin.in_degrees is not None and conventions.angle_unit is None:
        conventions = Conventions(**{**conventions.__dict__, "angle_unit": "deg" if kin.in_degrees else "rad"})
    elif kin.in_degrees is not None and conventions.angle_unit != ("deg" if kin.in_degrees else "rad"):
        raise LabFileError(
            f"--angle-unit {conventions.angle_unit}: {ik} says inDegrees={'yes' if kin.in_degrees else 'no'}"
        )
    force = None
    if grf is not None:
        forces = read_storage(grf)
        columns = vertical_force_columns(forces)
        if grf_column is not None:
            forces.column(grf_column, "the vertical force of this foot")
            columns = [grf_column]
        elif not columns:
            raise LabFileError(f"{grf}: no vertical force column (..._vy); name it with --grf-column")
        candidates = []
        for c in columns:
            ev = events_from_force(forces.time_s, forces.columns[c], f"{grf.name}:{c}", threshold_N)
            candidates.append((c, ev))
        if events is None and grf_column is None and len(candidates) > 1:
            cuts = [(c, ev, cut_strides(ev, t, {"moment": moment})) for c, ev in candidates]
            if not any(cut.strides for _, _, cut in cuts):
                raise LabFileError(
                    f"{ik}: side {side}: no complete stride under any vertical force of {grf} "
                    f"({', '.join(c for c, _ in candidates)}); {cuts[0][2].refusal_summary()}"
                )
            fitting = [(c, ev) for c, ev, cut in cuts if cut.strides and _fits_side(cut, ev)]
            if len(fitting) != 1:
                names = ", ".join(c for c, _ in (fitting or candidates))
                raise LabFileError(
                    f"{grf}: cannot tell which vertical force is side {side}'s ({names} "
                    f"{'fit' if fitting else 'none fits'} this ankle's moment); name it with --grf-column"
                )
            candidates = fitting
        column, force_events = candidates[0]
        force = (forces.time_s, forces.columns[column])
        events = events or force_events
    if events is None:
        raise LabFileError("events: give --grf (the vertical force), --events or --foot-strikes/--foot-offs")
    return LabTrial(
        label=str(ik), side=side, time_s=t, angle=angle, moment=moment, events=events,
        body_mass_kg=body_mass_kg, conventions=conventions, force=force, subject=subject,
        trial=trial or Path(ik).stem,
    )


def _fits_side(cut: StrideCut, events: GaitEvents) -> bool:
    """Do these strides' moments fit the events' foot (small in its swing)?"""
    try:
        check_side(cut.strides, "?", events.source)
    except LabFileError:
        return False
    return True


def trial_strides(trial: LabTrial) -> TrialResult:
    """Cut, check and convert one trial's strides (see module doc)."""
    signals = {"angle": trial.angle, "moment": trial.moment}
    covered = (float(trial.time_s[0]), float(trial.time_s[-1]))
    if trial.force is not None:
        covered = (max(covered[0], float(trial.force[0][0])), min(covered[1], float(trial.force[0][-1])))
    cut = cut_strides(trial.events, trial.time_s, signals, covered)
    if not cut.strides:
        raise LabFileError(f"{trial.label}: side {trial.side}: no complete stride; {cut.refusal_summary()}")
    check_side(cut.strides, trial.side, trial.events.source)
    resolved = resolve(trial.conventions, cut.strides, trial.body_mass_kg)
    weight_N = trial.body_mass_kg * GRAVITY_M_S2
    strides = []
    for s in cut.strides:
        curves = {
            "ankle_angle_deg": s.curves["angle"] * resolved.angle_factor,
            "ankle_moment_Nm_per_kg": s.curves["moment"] * resolved.moment_factor,
        }
        if trial.force is not None:
            at = s.start_s + PCT_GRID / 100.0 * s.duration_s
            curves["grf_vertical_bw"] = np.interp(at, *trial.force) / weight_N
        strides.append(Stride(s.start_s, s.duration_s, s.stance_pct, curves))
    return TrialResult(trial, strides, cut, resolved.notes)


def conditions(result: TrialResult, keep: str) -> tuple[dict[str, dict[str, np.ndarray]], dict[str, dict]]:
    """The trial's conditions: tables (columns on PCT_GRID) and metadata entries."""
    if keep not in KEEP:
        raise LabFileError(f"--strides {keep!r}: allowed: each, mean")
    t = result.trial
    base = f"{t.subject}_{t.trial}_{t.side}"
    who = {"body_mass_kg": round(t.body_mass_kg, 3), "subject": t.subject, "trial": t.trial}
    tables, entries = {}, {}
    if keep == "each":
        for k, s in enumerate(result.strides, start=1):
            name = f"{base}_stride{k}"
            tables[name] = {"gait_pct": PCT_GRID, **s.curves}
            entries[name] = {"stride_time_s": round(s.duration_s, 4), "stance_pct": round(s.stance_pct, 2), **who,
                             "description": f"{t.label} side {t.side}, stride from {s.start_s:.3f} s"}
        return tables, entries
    stack = {c: np.stack([s.curves[c] for s in result.strides]) for c in result.strides[0].curves}
    table = {"gait_pct": PCT_GRID}
    for c, values in stack.items():
        table[c] = values.mean(axis=0)
        table[f"{c}_sd"] = values.std(axis=0, ddof=1) if len(values) > 1 else np.zeros(PCT_GRID.size)
    times = np.array([s.duration_s for s in result.strides])
    tables[base] = table
    entries[base] = {
        "stride_time_s": round(float(times.mean()), 4),
        "stride_time_sd_s": round(float(times.std(ddof=1)), 4) if times.size > 1 else 0.0,
        "stance_pct": round(float(np.mean([s.stance_pct for s in result.strides])), 2),
        **who,
        "description": f"{t.label} side {t.side}: mean of {times.size} stride(s)",
    }
    return tables, entries


def import_trials(
    trials: list[LabTrial], keep: str, out: Path, name: str, source: str, licence: str
) -> tuple[DatasetMeta, list[TrialResult]]:
    """Every trial's conditions into one dataset folder (written whole or not at all)."""
    results = [trial_strides(t) for t in trials]
    tables: dict[str, dict[str, np.ndarray]] = {}
    entries: dict[str, dict] = {}
    for r in results:
        t, e = conditions(r, keep)
        clash = sorted(set(t) & set(tables))
        if clash:
            raise LabFileError(f"{r.trial.label}: condition {clash[0]} again; give each trial its own subject/trial")
        tables |= t
        entries |= e
    meta = write_dataset(out, name, source, licence, tables, entries, Path(trials[0].label))
    return meta, results
