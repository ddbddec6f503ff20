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

import os
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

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
from envs.gait_import import csv_records, write_dataset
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
    mass = float(mass_kg) if mass_kg is not None else model_mass_kg(model)
    if not 20.0 < mass <= 250.0:
        source = (
            f"--body-mass-kg {mass_kg:g}" if mass_kg is not None else f"{model}: its bodies' mass {mass:g} kg"
        )
        raise LabFileError(f"{source}: allowed 20..250 kg")
    return mass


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


class Recording(NamedTuple):
    """What a trial's files give for one side (LabTrial's fields of that name)."""

    time_s: np.ndarray
    angle: np.ndarray
    moment: np.ndarray
    events: GaitEvents
    conventions: Conventions
    force: tuple[np.ndarray, np.ndarray] | None = None


def opensim_recording(
    ik: Path,
    id_: Path,
    side: str,
    conventions: Conventions,
    grf: Path | None = None,
    grf_column: str | None = None,
    events: GaitEvents | None = None,
    threshold_N: float = CONTACT_THRESHOLD_N,
) -> Recording:
    """One side of an OpenSim trial: `ankle_angle_<side>` from the IK file, its `_moment` from
    the ID file (resampled to the IK's times), events given or from the GRF's vertical force
    (the column stated, or the one vertical column whose contacts this ankle's moment fits)."""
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
        unit = "deg" if kin.in_degrees else "rad"
        conventions = Conventions(**{**conventions.__dict__, "angle_unit": unit, "angle_unit_declared": True})
    elif kin.in_degrees is not None and conventions.angle_unit != ("deg" if kin.in_degrees else "rad"):
        raise LabFileError(
            f"--angle-unit {conventions.angle_unit}: {ik} says inDegrees={'yes' if kin.in_degrees else 'no'}"
        )
    force = None
    if grf is not None:
        forces = read_storage(grf)
        column, force_events = _this_foots_force(forces, grf_column, t, moment, side, ik, threshold_N)
        force = (forces.time_s, forces.columns[column])
        events = events or force_events
    if events is None:
        raise LabFileError("events: give --grf (the vertical force), --events or --foot-strikes/--foot-offs")
    return Recording(t, angle, moment, events, conventions, force)


def _this_foots_force(
    forces: Storage,
    grf_column: str | None,
    t: np.ndarray,
    moment: np.ndarray,
    side: str,
    ik: Path,
    threshold_N: float,
) -> tuple[str, GaitEvents]:
    """This foot's vertical force column of a GRF file and its events: the column named, the
    only vertical one, or the one vertical column whose contacts this ankle's moment fits
    (small in their swing), also when the events are given (the force is this foot's curve)."""
    grf = forces.path
    columns = vertical_force_columns(forces)
    if grf_column is not None:
        forces.column(grf_column, "the vertical force of this foot")
        columns = [grf_column]
    elif not columns:
        raise LabFileError(f"{grf}: no vertical force column (..._vy); name it with --grf-column")
    candidates = [
        (c, events_from_force(forces.time_s, forces.columns[c], f"{grf.name}:{c}", threshold_N))
        for c in columns
    ]
    if grf_column is None and len(candidates) > 1:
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
    return candidates[0]


def c3d_recording(
    path: Path,
    side: str,
    conventions: Conventions,
    events_from: str = "c3d",
    events: GaitEvents | None = None,
    angle_label: str | None = None,
    moment_label: str | None = None,
    component: int = 0,
    threshold_N: float = CONTACT_THRESHOLD_N,
) -> Recording:
    """One side of a C3D trial: the model's angle and moment points (Plug-in Gait's names by
    default), events given, from the EVENT section or from the force plates."""
    from envs import c3d_trial as c3d_io

    if events_from not in c3d_io.EVENT_SOURCES:
        raise LabFileError(f"--c3d-events {events_from!r}: allowed: {', '.join(c3d_io.EVENT_SOURCES)}")
    if component not in (0, 1, 2):
        raise LabFileError(f"--c3d-component {component}: allowed: 0, 1, 2 (X, Y, Z)")
    path = Path(path)
    c3d = c3d_io.load_c3d(path, force_plates=events is None and events_from == "force-plates")
    letter = c3d_io.SIDE_NAMES[side][1]
    t = c3d_io.point_time_s(c3d, path)
    angle = c3d_io.point(c3d, path, angle_label or f"{letter}AnkleAngles", component)
    moment = c3d_io.point(c3d, path, moment_label or f"{letter}AnkleMoment", component)
    if events is None:
        events = (
            c3d_io.section_events(c3d, path, side)
            if events_from == "c3d"
            else c3d_io.plate_events(c3d, path, t, moment, threshold_N)
        )
    return Recording(t, angle, moment, events, c3d_io.declared_conventions(c3d, path, conventions))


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
            entries[name] = {
                "stride_time_s": round(s.duration_s, 4),
                "stance_pct": round(s.stance_pct, 2),
                **who,
                "description": f"{t.label} side {t.side}, stride from {s.start_s:.3f} s",
            }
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
            raise LabFileError(
                f"{r.trial.label}: condition {clash[0]} again; give each trial its own subject/trial"
            )
        tables |= t
        entries |= e
    meta = write_dataset(out, name, source, licence, tables, entries, Path(trials[0].label))
    return meta, results


@dataclass(frozen=True)
class TrialSpec:
    """Where one trial's files are and whose it is: OpenSim (`ik`, `id`, optional `grf`) or a
    `c3d`; the mass from `model` or `body_mass_kg`; events from a CSV or two lists, else from
    the force (OpenSim) or the C3D (`c3d_events`)."""

    subject: str = "S01"
    trial: str | None = None
    side: str = "r"
    ik: Path | None = None
    id: Path | None = None
    grf: Path | None = None
    grf_column: str | None = None
    c3d: Path | None = None
    c3d_events: str = "c3d"
    model: Path | None = None
    body_mass_kg: float | None = None
    events: Path | None = None
    foot_strikes: str | None = None
    foot_offs: str | None = None


@dataclass(frozen=True)
class ReaderOptions:
    """Options every trial of an import shares."""

    conventions: Conventions = Conventions()
    threshold_N: float = CONTACT_THRESHOLD_N
    angle_label: str | None = None
    moment_label: str | None = None
    component: int = 0


def build_trial(spec: TrialSpec, options: ReaderOptions) -> LabTrial:
    """The LabTrial a TrialSpec names (one line if its files do not make one)."""
    opensim = spec.ik is not None or spec.id is not None
    if opensim == (spec.c3d is not None):
        raise LabFileError("trial: give --opensim-ik and --opensim-id, or --c3d (one of them)")
    if opensim and (spec.ik is None or spec.id is None):
        raise LabFileError("trial: --opensim-ik and --opensim-id go together")
    if spec.c3d is not None and (spec.grf is not None or spec.grf_column is not None):
        raise LabFileError("trial: --grf and --grf-column are for OpenSim trials; a C3D has its force plates")
    if spec.side not in SIDES:
        raise LabFileError(f"--side {spec.side!r}: allowed: r, l")
    mass = body_mass(spec.model, spec.body_mass_kg)
    events = choose_events(spec.side, spec.events, spec.foot_strikes, spec.foot_offs)
    if opensim:
        path = Path(spec.ik)
        recording = opensim_recording(
            path, spec.id, spec.side, options.conventions, spec.grf, spec.grf_column, events,
            options.threshold_N,
        )  # fmt: skip
    else:
        path = Path(spec.c3d)
        recording = c3d_recording(
            path, spec.side, options.conventions, spec.c3d_events, events, options.angle_label,
            options.moment_label, options.component, options.threshold_N,
        )  # fmt: skip
    return LabTrial(
        label=str(path),
        side=spec.side,
        body_mass_kg=mass,
        subject=spec.subject,
        trial=spec.trial or path.stem,
        **recording._asdict(),
    )


TRIAL_COLUMNS = (
    "subject",
    "trial",
    "side",
    "ik",
    "id",
    "grf",
    "grf_column",
    "c3d",
    "c3d_events",
    "model",
    "body_mass_kg",
    "events",
)


def read_trials_csv(path: Path) -> list[tuple[int, TrialSpec]]:
    """A list of trials, one row each: subject, trial, side and the TrialSpec's files (paths
    relative to this CSV's folder), e.g. `subject,trial,side,ik,id,grf,model`."""
    from sensing.tables import csv_dict_rows, open_csv

    path = Path(path)
    specs = []
    with open_csv(path) as f:
        reader = csv_dict_rows(path, f)  # a malformed row names the file and line
        header = [h.strip() for h in reader.fieldnames or []]
        unknown = [h for h in header if h not in TRIAL_COLUMNS]
        if unknown or "subject" not in header:
            raise LabFileError(
                f"{path}:1: columns {', '.join(unknown) or '(no subject)'}: "
                f"allowed {', '.join(TRIAL_COLUMNS)}; "
                "subject is required"
            )
        for line, row in csv_records(path, reader):
            if not row["subject"]:
                raise LabFileError(f"{path}:{line}: column subject: empty")
            files = {
                c: Path(os.path.normpath(path.parent / row[c]))
                for c in ("ik", "id", "grf", "c3d", "model", "events")
                if row.get(c)
            }
            mass = None
            if row.get("body_mass_kg"):
                try:
                    mass = float(row["body_mass_kg"])
                except ValueError:
                    raise LabFileError(
                        f"{path}:{line}: column body_mass_kg: {row['body_mass_kg'][:40]!r} is not a number"
                    ) from None
            spec = TrialSpec(
                subject=row["subject"],
                trial=row.get("trial") or None,
                side=row.get("side") or "r",
                grf_column=row.get("grf_column") or None,
                c3d_events=row.get("c3d_events") or "c3d",
                body_mass_kg=mass,
                **files,
            )
            specs.append((line, spec))
    if not specs:
        raise LabFileError(f"{path}: no trials")
    return specs


def trials_from_csv(path: Path, options: ReaderOptions) -> list[LabTrial]:
    """Every trial of a trials CSV, an error naming the row it comes from."""
    trials = []
    for line, spec in read_trials_csv(path):
        try:
            trials.append(build_trial(spec, options))
        except (ValueError, FileNotFoundError) as err:  # LabFileError, ConfigError, CsvFormatError
            raise LabFileError(f"{path}:{line}: {err}") from None
    return trials
