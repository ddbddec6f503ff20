"""Gait input: external ankle torque, reference angle and plantar forces for each stride.

Source: normative adult curves of Bovi et al. 2011 (`envs/data/gait/`, see its README), at 1 %
of the gait cycle and five walking speeds. A stride is drawn for a body mass and a walking speed
(interpolated between the speed classes XS, S, M, L), with stride-to-stride variability drawn
from the data's SD under the caller's random generator. Users may give their own digitised
torque and reference-angle curves as CSVs instead.

Sign conventions: dorsiflexion positive. Bovi's moment is the internal plantarflexor moment,
which equals the external dorsiflexing torque tau_A that the ground applies at the ankle, so
tau_A = moment_per_kg * body mass. The reference angle is Bovi's angle minus its 0 % value, so
foot strike is at 0 deg as in the paper's figure.
"""

from __future__ import annotations

import csv
import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from envs.config import GaitConfig
from sensing.tables import CsvFormatError, read_numeric_csv

DATA_DIR = Path(__file__).resolve().parent / "data" / "gait"
CURVES_CSV = DATA_DIR / "bovi2011_adult_curves.csv"
PARAMETERS_CSV = DATA_DIR / "bovi2011_adult_parameters.csv"
SPEED_CLASSES = ("XS", "S", "M", "L")
GRAVITY_M_S2 = 9.81
PCT_GRID = np.arange(101, dtype=float)


# Fields of TaskCurves a stride needs, in the order `GaitModel._packed_curves` packs them.
PACKED_FIELDS = (
    "angle_deg", "angle_sd_deg", "moment_Nm_per_kg", "moment_sd_Nm_per_kg", "grf_vertical_bw",
    "grf_vertical_sd_bw", "stride_time_s", "stride_time_sd_s", "stance_pct", "rear_share",
)
_SIZES = [PCT_GRID.size] * 6 + [1, 1, 1, PCT_GRID.size]
PACKED_SLICES = {
    f: (int(sum(_SIZES[:k])), int(sum(_SIZES[: k + 1]))) for k, f in enumerate(PACKED_FIELDS)
}


def _check_covers_cycle(path: Path, pct: np.ndarray) -> None:
    if np.any(np.diff(pct) <= 0):
        raise CsvFormatError(f"{path}: gait_pct must increase strictly")
    if pct[0] > 0.0 or pct[-1] < 100.0:
        raise CsvFormatError(
            f"{path}: gait_pct covers {pct[0]:g}..{pct[-1]:g} %, it must cover 0..100 %"
        )


def load_user_curve(path: Path, value_column: str) -> np.ndarray:
    """A user's digitised curve (columns gait_pct and `value_column`) resampled to 0..100 %."""
    data = read_numeric_csv(path, ["gait_pct", value_column])
    pct = np.asarray(data["gait_pct"])
    _check_covers_cycle(Path(path), pct)
    return np.interp(PCT_GRID, pct, np.asarray(data[value_column]))


@dataclass(frozen=True)
class TaskCurves:
    """Mean and SD curves of one task over 0..100 % of the gait cycle, plus timing."""

    angle_deg: np.ndarray
    angle_sd_deg: np.ndarray
    moment_Nm_per_kg: np.ndarray
    moment_sd_Nm_per_kg: np.ndarray
    grf_vertical_bw: np.ndarray
    grf_vertical_sd_bw: np.ndarray
    stride_time_s: float
    stride_time_sd_s: float
    stance_pct: float
    speed_per_height_1_s: float

    def blend(self, other: TaskCurves, weight: float) -> TaskCurves:
        """Linear interpolation toward `other` (weight 0 gives self, 1 gives other)."""
        mix = {}
        for name in self.__dataclass_fields__:
            a, b = getattr(self, name), getattr(other, name)
            mix[name] = (1.0 - weight) * a + weight * b
        return TaskCurves(**mix)


def load_bovi(curves_csv: Path = CURVES_CSV, parameters_csv: Path = PARAMETERS_CSV) -> dict:
    """All tasks of the bundled Bovi 2011 data as TaskCurves, keyed by task name."""
    columns = [
        "task", "pct_gait_cycle", "ankle_angle_deg_mean", "ankle_angle_deg_sd",
        "ankle_moment_Nm_per_kg_mean", "ankle_moment_Nm_per_kg_sd",
        "grf_vertical_bw_mean", "grf_vertical_bw_sd",
    ]
    curves = read_numeric_csv(curves_csv, columns, text=("task",))
    params = read_numeric_csv(parameters_csv, ["mean", "sd"])
    with Path(parameters_csv).open(newline="") as f:
        names = [(r["parameter"], r["task"]) for r in csv.DictReader(f)]
    table = {key: (m, s) for key, m, s in zip(names, params["mean"], params["sd"])}
    tasks = np.asarray(curves["task"])
    result = {}
    for task in dict.fromkeys(curves["task"]):
        rows = tasks == task
        pct = np.asarray(curves["pct_gait_cycle"])[rows]
        _check_covers_cycle(Path(curves_csv), pct)

        def col(name: str, rows: np.ndarray = rows, pct: np.ndarray = pct) -> np.ndarray:
            return np.interp(PCT_GRID, pct, np.asarray(curves[name])[rows])

        result[task] = TaskCurves(
            angle_deg=col("ankle_angle_deg_mean"),
            angle_sd_deg=col("ankle_angle_deg_sd"),
            moment_Nm_per_kg=col("ankle_moment_Nm_per_kg_mean"),
            moment_sd_Nm_per_kg=col("ankle_moment_Nm_per_kg_sd"),
            grf_vertical_bw=col("grf_vertical_bw_mean"),
            grf_vertical_sd_bw=col("grf_vertical_bw_sd"),
            stride_time_s=table[("Stride time [s]", task)][0],
            stride_time_sd_s=table[("Stride time [s]", task)][1],
            stance_pct=table[("Stance time [%GC]", task)][0],
            speed_per_height_1_s=table[("Gait speed / BH [%BH / s]", task)][0] / 100.0,
        )
    return result


@dataclass(frozen=True)
class Stride:
    """One stride's inputs over 0..100 % of its gait cycle (PCT_GRID) and its duration; from
    `sample_strides`, every field has a leading axis over strides."""

    duration_s: float | np.ndarray
    stance_pct: float | np.ndarray
    tau_ext_Nm: np.ndarray
    theta_ref_deg: np.ndarray
    force_vertical_N: np.ndarray
    force_rear_N: np.ndarray
    force_fore_N: np.ndarray

    def row(self, k: int) -> Stride:
        """Stride k of a batch."""
        return Stride(*(np.asarray(getattr(self, f))[k] for f in self.__dataclass_fields__))


class GaitModel:
    """Draws strides for a subject: body mass, walking speed, variability (see module doc)."""

    def __init__(self, cfg: GaitConfig) -> None:
        self.cfg = cfg
        self.tasks = load_bovi()
        self.speed_classes_m_s = {
            t: self.tasks[t].speed_per_height_1_s * cfg.subject_height_m for t in SPEED_CLASSES
        }
        if cfg.walking_speed_m_s is not None:
            self.check_speed(cfg.walking_speed_m_s, "gait.walking_speed_m_s")
        self.user_torque = (
            load_user_curve(cfg.torque_csv, f"torque_{cfg.torque_unit}") if cfg.torque_csv else None
        )
        self.user_reference_deg = (
            load_user_curve(cfg.reference_csv, "angle_deg") if cfg.reference_csv else None
        )

    @property
    def speed_range_m_s(self) -> tuple[float, float]:
        speeds = self.speed_classes_m_s.values()
        return min(speeds), max(speeds)

    def check_speed(self, speed_m_s: float, field: str) -> None:
        lo, hi = self.speed_range_m_s
        if not lo <= speed_m_s <= hi:
            raise ValueError(
                f"{field}={speed_m_s}: must lie between the slowest and fastest class, "
                f"{lo:.2f}..{hi:.2f} m/s (XS..L for a {self.cfg.subject_height_m} m subject)"
            )

    def curves_at(self, speed_m_s: float | None) -> TaskCurves:
        """The configured task, or the speed classes interpolated at `speed_m_s`."""
        if speed_m_s is None:
            return self.tasks[self.cfg.task]
        classes = sorted(SPEED_CLASSES, key=self.speed_classes_m_s.get)
        speeds = [self.speed_classes_m_s[c] for c in classes]
        k = int(np.clip(np.searchsorted(speeds, speed_m_s) - 1, 0, len(classes) - 2))
        weight = float(np.clip((speed_m_s - speeds[k]) / (speeds[k + 1] - speeds[k]), 0.0, 1.0))
        return self.tasks[classes[k]].blend(self.tasks[classes[k + 1]], weight)

    @functools.lru_cache(maxsize=4096)  # noqa: B019 - one model per batch, few speeds/episode
    def _packed_curves(self, speed_m_s: float | None) -> np.ndarray:
        """The curves at a speed plus the rearfoot share, packed in one row (PACKED_FIELDS)
        so that a batch of strides stacks them in one call."""
        c = self.curves_at(speed_m_s)
        values = [getattr(c, f) for f in PACKED_FIELDS[:-1]] + [self.rear_share(c.stance_pct)]
        return np.concatenate([np.atleast_1d(v) for v in values])

    def packed_curves(self, speed_m_s: np.ndarray) -> np.ndarray:
        """Rows of `_packed_curves` for each speed (NaN: the configured speed or the task's)."""
        default_speed = self.cfg.walking_speed_m_s
        unique, inverse = np.unique(speed_m_s, return_inverse=True)
        rows = [self._packed_curves(default_speed if np.isnan(v) else float(v)) for v in unique]
        return np.stack(rows)[inverse.reshape(-1)]

    def rear_share(self, stance_pct: float) -> np.ndarray:
        """The rearfoot's share of the vertical force over the cycle, by the lever rule on the
        CoP between the two sensing modules (0..1)."""
        cop = self.cfg.cop
        stance_fraction = np.clip(PCT_GRID / stance_pct, 0.0, 1.0)
        x_cop = np.interp(stance_fraction, cop.stance_fraction, cop.cop_fraction)
        x_rear, x_fore = cop.rear_sensor_fraction, cop.fore_sensor_fraction
        return np.clip((x_fore - x_cop) / (x_fore - x_rear), 0.0, 1.0)

    def sample_stride(
        self,
        rng: np.random.Generator,
        body_mass_kg: float | None = None,
        speed_m_s: float | None = None,
        variability: float | None = None,
    ) -> Stride:
        """One stride; variability scales the data's SD (0 gives the mean curves exactly)."""
        mass = self.cfg.body_mass_kg if body_mass_kg is None else body_mass_kg
        spread = self.cfg.stride_variability if variability is None else variability
        speed = np.nan if speed_m_s is None else speed_m_s
        return self.sample_strides([rng], np.array([mass]), np.array([speed]), np.array([spread])).row(0)

    def sample_strides(
        self,
        rngs: list[np.random.Generator],
        body_mass_kg: np.ndarray,
        speed_m_s: np.ndarray,
        variability: np.ndarray,
        packed: np.ndarray | None = None,
    ) -> Stride:
        """One stride per generator, in one go (fields gain a leading axis). Speed NaN: the
        configured speed, or the task's own. Generator i decides stride i alone. `packed`:
        `packed_curves(speed_m_s)` if the caller keeps it (it changes only with the speed)."""
        packed = self.packed_curves(speed_m_s) if packed is None else packed
        z = np.stack([rng.standard_normal(4) for rng in rngs]) * variability[:, None]
        z_time, z_moment, z_angle, z_force = (z[:, k : k + 1] for k in range(4))

        def field(name: str) -> np.ndarray:
            start, stop = PACKED_SLICES[name]
            return packed[:, start] if stop == start + 1 else packed[:, start:stop]

        stride_time = field("stride_time_s")
        duration = np.maximum(stride_time + z_time[:, 0] * field("stride_time_sd_s"), 0.3 * stride_time)
        mass = body_mass_kg[:, None]
        if self.user_torque is not None:
            per_kg = self.cfg.torque_unit == "Nm_per_kg"
            tau = np.broadcast_to(self.user_torque * (mass if per_kg else 1.0), (len(rngs), PCT_GRID.size))
        else:
            tau = (field("moment_Nm_per_kg") + z_moment * field("moment_sd_Nm_per_kg")) * mass
        if self.user_reference_deg is not None:
            ref = np.broadcast_to(self.user_reference_deg, tau.shape)
        else:
            angle = field("angle_deg") + z_angle * field("angle_sd_deg")
            ref = angle - angle[:, :1]
        fz = np.maximum(field("grf_vertical_bw") + z_force * field("grf_vertical_sd_bw"), 0.0)
        fz = fz * mass * GRAVITY_M_S2
        rear = fz * field("rear_share")
        return Stride(duration, field("stance_pct"), tau, ref, fz, rear, fz - rear)
