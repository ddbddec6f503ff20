"""The gait dataset format: a folder of per-condition curves over the gait cycle plus metadata.

A dataset is a folder holding `dataset.yaml` (name, source, licence, body mass, and per
condition: its CSV, stride time, stance fraction, walking speed, body mass) and one CSV per
condition (a subject, a trial or a speed class) with the columns

    gait_pct                                   required, 0..100, increasing (heel strike at 0)
    ankle_angle_deg                            required, dorsiflexion positive
    ankle_moment_Nm_per_kg | ankle_moment_Nm   required (one of), internal plantarflexor moment
    grf_vertical_bw | grf_vertical_N           optional, vertical ground reaction force
    cop_fraction                               optional, CoP along the foot (0 heel .. 1 toe)
    <column>_sd                                optional SD of any of these (stride variability)

Other columns are ignored. Curves in N m or N are divided by the condition's body mass (and g)
so that a stride drawn for another body mass scales them. Every input of a stride comes from
the dataset: the curves, the stride time and the stance fraction (the forces, so the sensed
heel strikes too). The full description, and how forces are derived when a dataset has none,
is in docs/gait-datasets.md.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path, PurePosixPath, PureWindowsPath

import numpy as np
from pydantic import Field, field_validator

from configs.schema import ConfigError, StrictModel
from sensing.tables import CsvFormatError, open_csv, read_numeric_csv

GRAVITY_M_S2 = 9.81
PCT_GRID = np.arange(101, dtype=float)
META_FILE = "dataset.yaml"
GAIT_DATA_DIR = Path(__file__).resolve().parent / "data" / "gait"
BOVI_DIR = GAIT_DATA_DIR / "bovi2011"
ALTERNATIVES = {
    "moment": ("ankle_moment_Nm_per_kg", "ankle_moment_Nm"),
    "grf": ("grf_vertical_bw", "grf_vertical_N"),
}


class ConditionMeta(StrictModel):
    """One condition of a dataset: its CSV (in the dataset folder) and its timing."""

    file: str  # a path inside the dataset folder (no absolute path, no ..)
    stride_time_s: float = Field(gt=0.2, le=5.0)
    stride_time_sd_s: float = Field(0.0, ge=0.0)
    stance_pct: float = Field(gt=20.0, lt=95.0)  # the stance fraction, in % of the cycle
    walking_speed_m_s: float | None = Field(None, gt=0.0, le=5.0)
    body_mass_kg: float | None = Field(None, gt=20.0, le=250.0)  # None: the dataset's
    subject: str | None = None  # whose walk it is (a scenario set may group conditions by it)
    trial: str | None = None
    description: str = ""

    @field_validator("file")
    @classmethod
    def _inside_the_folder(cls, file: str) -> str:
        path = PurePosixPath(file.replace("\\", "/"))
        if not file or path.is_absolute() or ".." in path.parts or PureWindowsPath(file).drive:
            raise ValueError("must name a CSV inside the dataset folder (a relative path without ..)")
        return file


class DatasetMeta(StrictModel):
    """`dataset.yaml`: where the curves come from, under which licence, for whom."""

    name: str
    source: str
    licence: str
    body_mass_kg: float = Field(gt=20.0, le=250.0)  # the subjects' mean (or the one subject's)
    height_m: float | None = Field(None, gt=1.0, le=2.5)  # walking speeds were measured at it
    speed_conditions: list[str] = []  # conditions a walking speed interpolates between
    conditions: dict[str, ConditionMeta] = Field(min_length=1)


@dataclass(frozen=True)
class TaskCurves:
    """Mean and SD curves of one condition over 0..100 % of the gait cycle (PCT_GRID), per kg
    of body mass, plus timing. `cop_fraction` None: the CoP follows `gait.cop`'s model."""

    angle_deg: np.ndarray
    angle_sd_deg: np.ndarray
    moment_Nm_per_kg: np.ndarray
    moment_sd_Nm_per_kg: np.ndarray
    grf_vertical_bw: np.ndarray
    grf_vertical_sd_bw: np.ndarray
    stride_time_s: float
    stride_time_sd_s: float
    stance_pct: float
    walking_speed_m_s: float
    cop_fraction: np.ndarray | None = None

    def blend(self, other: TaskCurves, weight: float) -> TaskCurves:
        """Linear interpolation toward `other` (weight 0 gives self, 1 gives other)."""
        mix = {}
        for name in self.__dataclass_fields__:
            a, b = getattr(self, name), getattr(other, name)
            mix[name] = None if a is None or b is None else (1.0 - weight) * a + weight * b
        return TaskCurves(**mix)


@dataclass(frozen=True)
class GaitDataset:
    """A loaded dataset: its metadata and every condition's curves on PCT_GRID. Conditions
    without a measured force carry `derived_forces` (see docs/gait-datasets.md)."""

    folder: Path
    meta: DatasetMeta
    curves: dict[str, TaskCurves]
    derived_forces: tuple[str, ...]

    @property
    def conditions(self) -> list[str]:
        return list(self.meta.conditions)


def check_gait_pct(path: Path, pct: np.ndarray, first_data_line: int = 2) -> None:
    """gait_pct must increase strictly and cover 0..100 %; the error names the file, the line
    (data starting at `first_data_line`) and the column."""
    bad = np.flatnonzero(np.diff(pct) <= 0)
    if bad.size:
        k = int(bad[0]) + 1
        raise CsvFormatError(
            f"{path}:{first_data_line + k}: column gait_pct: {pct[k]:g} after {pct[k - 1]:g}, "
            "gait_pct must increase strictly"
        )
    if pct[0] > 0.0 or pct[-1] < 100.0:
        raise CsvFormatError(
            f"{path}: column gait_pct covers {pct[0]:g}..{pct[-1]:g} %, it must cover 0..100 %"
        )


def _header(path: Path) -> list[str]:
    with open_csv(path) as f:
        return [h.strip() for h in f.readline().split(",")]


def _pick(path: Path, header: list[str], quantity: str, required: bool) -> str | None:
    present = [c for c in ALTERNATIVES[quantity] if c in header]
    if len(present) > 1:
        raise CsvFormatError(f"{path}:1: columns {' and '.join(present)} both given; keep one")
    if not present and required:
        raise CsvFormatError(
            f"{path}:1: missing column {' or '.join(ALTERNATIVES[quantity])}; header has {', '.join(header)}"
        )
    return present[0] if present else None


def grf_template_bw() -> tuple[np.ndarray, np.ndarray, float]:
    """Mean and SD vertical force (body weights) of Bovi's Natural walking and its stance %:
    the shape given to a dataset's vertical force when it has none."""
    bovi = load_dataset(BOVI_DIR).curves["Natural"]
    return bovi.grf_vertical_bw, bovi.grf_vertical_sd_bw, bovi.stance_pct


def derive_forces(
    moment_Nm_per_kg: np.ndarray,
    stance_pct: float,
    foot_length_m: float,
    ankle_fraction: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertical force (mean, SD; body weights) and CoP for a condition without forces.

    Fz: the level-walking template (Bovi Natural) warped so that its stance ends at this
    condition's stance_pct, zero in swing. CoP: from the moment balance about the ankle,
    M = Fz g (x_cop - x_ankle) L_foot per kg, so the forefoot loads when the moment says so;
    clipped to the foot, and NaN (the CoP model takes over) where Fz < 0.1 body weight."""
    template, template_sd, template_stance = grf_template_bw()
    source_pct = np.clip(PCT_GRID * template_stance / stance_pct, 0.0, 100.0)
    in_stance = stance_pct > PCT_GRID
    fz = np.where(in_stance, np.interp(source_pct, PCT_GRID, template), 0.0)
    fz_sd = np.where(in_stance, np.interp(source_pct, PCT_GRID, template_sd), 0.0)
    return fz, fz_sd, cop_from_moment(moment_Nm_per_kg, fz, foot_length_m, ankle_fraction)


def cop_from_moment(
    moment_Nm_per_kg: np.ndarray, fz_bw: np.ndarray, foot_length_m: float, ankle_fraction: float
) -> np.ndarray:
    """The CoP (fraction of the foot from the heel) that balances the moment about the ankle,
    M = Fz g (x_cop - x_ankle) L_foot per kg; clipped to the foot, NaN where Fz < 0.1 body
    weight (the gait.cop progression model takes over there)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        lever_m = moment_Nm_per_kg / (fz_bw * GRAVITY_M_S2)
    cop = np.clip(ankle_fraction + lever_m / foot_length_m, 0.0, 1.0)
    return np.where(fz_bw >= 0.1, cop, np.nan)


def _condition_curves(
    folder: Path, name: str, cond: ConditionMeta, mass_kg: float
) -> tuple[TaskCurves, bool]:
    path = folder / cond.file
    if not path.resolve().is_relative_to(Path(folder).resolve()):
        raise ConfigError(
            f"{folder / META_FILE}: conditions.{name}.file={cond.file[:80]!r} leads out of the dataset "
            f"folder (to {str(path.resolve())[:80]}); a dataset reads only its own files"
        )
    header = _header(path)
    moment_col = _pick(path, header, "moment", True)
    grf_col = _pick(path, header, "grf", False)
    cols = ["gait_pct", "ankle_angle_deg", moment_col] + ([grf_col] if grf_col else [])
    optional = tuple(f"{c}_sd" for c in cols[1:]) + ("cop_fraction",)
    data = read_numeric_csv(path, cols, optional=optional)
    pct = np.asarray(data["gait_pct"])
    check_gait_pct(path, pct)

    def col(column: str, scale: float = 1.0) -> np.ndarray:
        if column not in data:
            return np.zeros(PCT_GRID.size)
        return np.interp(PCT_GRID, pct, np.asarray(data[column])) / scale

    moment_scale = mass_kg if moment_col == "ankle_moment_Nm" else 1.0
    grf_scale = mass_kg * GRAVITY_M_S2 if grf_col == "grf_vertical_N" else 1.0
    cop = col("cop_fraction") if "cop_fraction" in data else None
    if cop is not None and (cop.min() < 0.0 or cop.max() > 1.0):
        raise CsvFormatError(f"{path}: cop_fraction must lie in 0..1 (fraction of foot length from the heel)")
    return TaskCurves(
        angle_deg=col("ankle_angle_deg"),
        angle_sd_deg=col("ankle_angle_deg_sd"),
        moment_Nm_per_kg=col(moment_col, moment_scale),
        moment_sd_Nm_per_kg=col(f"{moment_col}_sd", moment_scale),
        grf_vertical_bw=col(grf_col, grf_scale) if grf_col else np.zeros(PCT_GRID.size),
        grf_vertical_sd_bw=col(f"{grf_col}_sd", grf_scale) if grf_col else np.zeros(PCT_GRID.size),
        stride_time_s=cond.stride_time_s,
        stride_time_sd_s=cond.stride_time_sd_s,
        stance_pct=cond.stance_pct,
        walking_speed_m_s=np.nan if cond.walking_speed_m_s is None else cond.walking_speed_m_s,
        cop_fraction=cop,
    ), grf_col is None


def read_meta(folder: Path) -> DatasetMeta:
    """A dataset's `dataset.yaml`, validated (one-line ConfigError otherwise); read once per
    modification (every GaitConfig checks its task against it)."""
    path = Path(folder).resolve() / META_FILE
    if not path.is_file():
        raise ConfigError(f"gait dataset {folder}: no {META_FILE} in it (see docs/gait-datasets.md)")
    return _read_meta(path, path.stat().st_mtime_ns)


@functools.lru_cache(maxsize=64)
def _read_meta(path: Path, stamp_ns: int) -> DatasetMeta:
    from pydantic import ValidationError

    from configs.schema import safe_load_yaml, short_repr
    from configs.untrusted import MAX_YAML_BYTES, read_text

    tree = safe_load_yaml(read_text(path, str(path), MAX_YAML_BYTES), str(path))
    try:
        meta = DatasetMeta.model_validate(tree)
    except ValidationError as err:
        first = err.errors()[0]
        key = ".".join(str(p) for p in first["loc"])
        msg = first["msg"].removeprefix("Value error, ")
        raise ConfigError(f"{path}: {key}={short_repr(first.get('input'))}: {msg}") from None
    unknown = [c for c in meta.speed_conditions if c not in meta.conditions]
    if unknown:
        raise ConfigError(f"{path}: speed_conditions {unknown} are not conditions of the dataset")
    slow = [c for c in meta.speed_conditions if meta.conditions[c].walking_speed_m_s is None]
    if slow:
        raise ConfigError(f"{path}: speed_conditions {slow} need a walking_speed_m_s")
    return meta


@functools.lru_cache(maxsize=16)
def _load(folder: Path, stamp_ns: int, foot_length_m: float, ankle_fraction: float) -> GaitDataset:
    meta = read_meta(folder)
    curves, derived = {}, []
    for name, cond in meta.conditions.items():
        mass = cond.body_mass_kg or meta.body_mass_kg
        c, missing_force = _condition_curves(folder, name, cond, mass)
        if missing_force:
            fz, fz_sd, cop = derive_forces(c.moment_Nm_per_kg, c.stance_pct, foot_length_m, ankle_fraction)
            given_cop = c.cop_fraction
            cop = cop if given_cop is None else given_cop
            c = TaskCurves(
                **{**c.__dict__, "grf_vertical_bw": fz, "grf_vertical_sd_bw": fz_sd, "cop_fraction": cop}
            )
            derived.append(name)
        curves[name] = c
    return GaitDataset(folder, meta, curves, tuple(derived))


def load_dataset(folder: Path, foot_length_m: float = 0.26, ankle_fraction: float = 0.22) -> GaitDataset:
    """A dataset folder, read once per modification of its files (cached)."""
    folder = Path(folder).resolve()
    files = [p for p in folder.iterdir() if p.is_file()] if folder.is_dir() else []
    stamp_ns = max((p.stat().st_mtime_ns for p in files), default=0)  # any file changed: reread
    return _load(folder, stamp_ns, foot_length_m, ankle_fraction)
