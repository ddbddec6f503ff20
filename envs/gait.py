"""Gait input: external ankle torque, reference angle and plantar forces for each stride.

Source: a gait dataset (`gait.dataset`, the format of envs/gait_dataset.py); by default the
normative adult curves of Bovi et al. 2011 shipped in that format (`envs/data/gait/bovi2011/`),
at 1 % of the gait cycle, one condition per task and speed class. A stride is drawn for a body
mass and a walking speed (interpolated between the dataset's speed conditions, XS, S, M, L for
Bovi) or for one condition, with stride-to-stride variability drawn from the data's SD under
the caller's random generator. Stride time, stance fraction, curves and forces all come from
the dataset. `gait.torque_csv` and `gait.reference_csv` replace only those two curves.

Sign conventions: dorsiflexion positive. The moment is the internal plantarflexor moment,
which equals the external dorsiflexing torque tau_A that the ground applies at the ankle, so
tau_A = moment_per_kg * body mass. The reference angle is the dataset's angle minus its 0 %
value, so foot strike is at 0 deg as in the paper's figure.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from envs.env_config import GaitConfig
from envs.gait_dataset import (
    BOVI_DIR,
    GRAVITY_M_S2,
    PCT_GRID,
    TaskCurves,
    check_gait_pct,
    load_dataset,
)
from sensing.tables import CsvFormatError, read_numeric_csv

__all__ = ["GRAVITY_M_S2", "PCT_GRID", "GaitModel", "Stride", "TaskCurves"]

# Fields of TaskCurves a stride needs, in the order `GaitModel._packed_curves` packs them.
PACKED_FIELDS = (
    "angle_deg", "angle_sd_deg", "moment_Nm_per_kg", "moment_sd_Nm_per_kg", "grf_vertical_bw",
    "grf_vertical_sd_bw", "stride_time_s", "stride_time_sd_s", "stance_pct", "rear_share",
)
_SIZES = [PCT_GRID.size] * 6 + [1, 1, 1, PCT_GRID.size]
PACKED_SLICES = {
    f: (int(sum(_SIZES[:k])), int(sum(_SIZES[: k + 1]))) for k, f in enumerate(PACKED_FIELDS)
}
TORQUE_UNITS = ("Nm", "Nm_per_kg")


def load_user_curve(path: Path, value_column: str) -> np.ndarray:
    """A user's digitised curve (columns gait_pct and `value_column`) resampled to 0..100 %.
    A torque file in the other unit names the setting that reads it."""
    try:
        data = read_numeric_csv(path, ["gait_pct", value_column])
    except CsvFormatError as exc:
        header = Path(path).read_bytes().partition(b"\n")[0] if Path(path).is_file() else b""
        names = {h.strip() for h in header.decode("utf-8-sig", errors="replace").split(",")}
        held = [c for c in (f"torque_{u}" for u in TORQUE_UNITS) if c in names and c != value_column]
        if value_column.startswith("torque_") and value_column not in names and held:
            unit = held[0].removeprefix("torque_")
            raise CsvFormatError(f"{exc} (the file holds {held[0]}: --set gait.torque_unit={unit})") from None
        raise
    pct = np.asarray(data["gait_pct"])
    check_gait_pct(Path(path), pct)
    return np.interp(PCT_GRID, pct, np.asarray(data[value_column]))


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
    """Draws strides for a subject: body mass, walking speed or condition, variability (see
    module doc)."""

    def __init__(self, cfg: GaitConfig) -> None:
        self.cfg = cfg
        self.dataset = load_dataset(cfg.dataset or BOVI_DIR, cfg.cop.foot_length_m, cfg.cop.ankle_fraction)
        self.tasks = self.dataset.curves
        meta = self.dataset.meta
        # speeds measured at the dataset's height scale with the subject's (speed / height)
        scale = cfg.subject_height_m / meta.height_m if meta.height_m else 1.0
        self.speed_classes_m_s = {
            c: self.tasks[c].walking_speed_m_s * scale for c in meta.speed_conditions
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
    def conditions(self) -> list[str]:
        return self.dataset.conditions

    @property
    def condition_masses_kg(self) -> list[float]:
        """Each condition's subject's body mass (the dataset's where a condition gives none)."""
        meta = self.dataset.meta
        return [c.body_mass_kg or meta.body_mass_kg for c in meta.conditions.values()]

    @property
    def speed_range_m_s(self) -> tuple[float, float]:
        """Slowest and fastest speed condition (NaN, NaN for a dataset without any)."""
        speeds = self.speed_classes_m_s.values()
        return (min(speeds), max(speeds)) if speeds else (np.nan, np.nan)

    def check_speed(self, speed_m_s: float, field: str) -> None:
        if not self.speed_classes_m_s:
            raise ValueError(
                f"{field}={speed_m_s}: gait dataset {self.dataset.meta.name} has no speed_conditions "
                "to interpolate between; choose a condition with gait.task"
            )
        lo, hi = self.speed_range_m_s
        if not lo <= speed_m_s <= hi:
            names = "..".join([min(self.speed_classes_m_s, key=self.speed_classes_m_s.get),
                               max(self.speed_classes_m_s, key=self.speed_classes_m_s.get)])
            raise ValueError(
                f"{field}={speed_m_s}: must lie between the slowest and fastest condition, "
                f"{lo:.2f}..{hi:.2f} m/s ({names} for a {self.cfg.subject_height_m} m subject)"
            )

    def curves_at(self, speed_m_s: float | None, condition: str | None = None) -> TaskCurves:
        """A condition's curves (the configured task by default), or the speed conditions
        interpolated at `speed_m_s`."""
        if speed_m_s is None:
            return self.tasks[condition or self.cfg.task]
        classes = sorted(self.speed_classes_m_s, key=self.speed_classes_m_s.get)
        speeds = [self.speed_classes_m_s[c] for c in classes]
        if len(classes) == 1:
            return self.tasks[classes[0]]
        k = int(np.clip(np.searchsorted(speeds, speed_m_s) - 1, 0, len(classes) - 2))
        weight = float(np.clip((speed_m_s - speeds[k]) / (speeds[k + 1] - speeds[k]), 0.0, 1.0))
        return self.tasks[classes[k]].blend(self.tasks[classes[k + 1]], weight)

    @functools.lru_cache(maxsize=4096)  # noqa: B019 - one model per batch, few speeds/episode
    def _packed_curves(self, speed_m_s: float | None, condition: str | None = None) -> np.ndarray:
        """The curves at a speed (or of a condition) plus the rearfoot share, packed in one
        row (PACKED_FIELDS) so that a batch of strides stacks them in one call."""
        return self.pack(self.curves_at(speed_m_s, condition))

    def pack(self, curves: TaskCurves) -> np.ndarray:
        """One condition's curves (of any dataset) and its rearfoot share in one PACKED_FIELDS row."""
        values = [getattr(curves, f) for f in PACKED_FIELDS[:-1]] + [self.rear_share(curves)]
        return np.concatenate([np.atleast_1d(v) for v in values])

    def packed_curves(self, speed_m_s: np.ndarray, condition: np.ndarray | None = None) -> np.ndarray:
        """Rows of `_packed_curves` for each speed (NaN: the configured speed or the task's)
        or, where `condition` (an index into `conditions`) is >= 0, of that condition."""
        default_speed = self.cfg.walking_speed_m_s
        index = np.full(len(speed_m_s), -1) if condition is None else np.asarray(condition)
        # a cached row per ankle (cheaper than finding the distinct keys with np.unique first)
        rows = [
            self._packed_curves(None, self.conditions[c]) if c >= 0
            else self._packed_curves(default_speed if math.isnan(v) else v)
            for v, c in zip(np.asarray(speed_m_s, dtype=float).tolist(), index.astype(np.int64).tolist())
        ]
        return np.stack(rows)

    def rear_share(self, curves: TaskCurves) -> np.ndarray:
        """The rearfoot's share of the vertical force over the cycle, by the lever rule on the
        CoP between the two sensing modules (0..1). The CoP is the dataset's (or derived from
        its moment) where it has one, else `gait.cop`'s progression over the stance."""
        cop = self.cfg.cop
        stance_fraction = np.clip(PCT_GRID / curves.stance_pct, 0.0, 1.0)
        x_cop = np.interp(stance_fraction, cop.stance_fraction, cop.cop_fraction)
        if curves.cop_fraction is not None:
            x_cop = np.where(np.isnan(curves.cop_fraction), x_cop, curves.cop_fraction)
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
