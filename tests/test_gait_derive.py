"""The derived stance fractions, stride times and vertical forces (envs/gait_derive.py,
docs/gait-datasets.md) against the modes where the value was measured."""

from __future__ import annotations

import numpy as np
import yaml

from envs.gait_dataset import BOVI_DIR, derive_forces, load_dataset, read_meta
from envs.gait_derive import (
    STRIDE_TIME_CV,
    stance_pct_from_force,
    stance_pct_from_moment,
    stride_time_from_stance,
)
from envs.walks import CAMARGO_DIR, REZNICK_DIR

# Bovi's tasks with a push-off (heel walking has no plantarflexor peak to end stance after)
BOVI_PUSH_OFF = ("Natural", "XS", "S", "M", "L", "Toe", "Ascending", "Descending")


def _measured_stance() -> dict[str, tuple[np.ndarray, float]]:
    """Moment curve and measured stance of every mode whose stance is known: Bovi's force-plate
    stance times, and the stance of Camargo's level and Reznick's force curves."""
    bovi = load_dataset(BOVI_DIR)
    known = {f"bovi:{t}": (bovi.curves[t].moment_Nm_per_kg, bovi.curves[t].stance_pct) for t in BOVI_PUSH_OFF}
    for folder, condition in ((CAMARGO_DIR, "level"), (REZNICK_DIR, "speed_change")):
        c = load_dataset(folder).curves[condition]
        known[f"{folder.name}:{condition}"] = (c.moment_Nm_per_kg, stance_pct_from_force(c.grf_vertical_bw))
    return known


def test_stance_from_the_moment_lands_within_2_5_points_of_every_measured_stance() -> None:
    errors = {k: stance_pct_from_moment(m) - stance for k, (m, stance) in _measured_stance().items()}
    assert len(errors) == 10
    assert max(abs(e) for e in errors.values()) < 2.5, errors
    assert np.mean(np.abs(list(errors.values()))) < 1.6, errors


def test_stance_from_the_force_matches_the_published_derivations() -> None:
    # LocoHub's SOURCE notes: 61.7 % (Camargo level) and 66.6 % (Reznick) from the mean vGRF at 5 % BW
    camargo = load_dataset(CAMARGO_DIR).curves["level"].grf_vertical_bw
    reznick = load_dataset(REZNICK_DIR).curves["speed_change"].grf_vertical_bw
    assert abs(stance_pct_from_force(camargo) - 61.7) < 0.15
    assert abs(stance_pct_from_force(reznick) - 66.6) < 0.15
    bovi = load_dataset(BOVI_DIR).curves
    for task in ("Natural", "XS", "S", "M", "L"):  # and Bovi's force plates' stance times
        assert abs(stance_pct_from_force(bovi[task].grf_vertical_bw) - bovi[task].stance_pct) < 1.1


def test_the_swing_rule_against_bovis_measured_stride_times() -> None:
    meta = read_meta(BOVI_DIR).conditions
    errors = {t: stride_time_from_stance(c.stance_pct) / c.stride_time_s - 1.0 for t, c in meta.items()}
    level_pace = ("Natural", "S", "Toe", "Heel", "Descending")  # self-selected level pace: within 3 %
    assert all(abs(errors[t]) < 0.03 for t in level_pace), errors
    # its failures, which the docs state: fast walking (+18 %) and stair ascent (-20 %), why
    # stairs take Bovi's measured stride times
    assert 0.15 < errors["L"] < 0.22 and -0.22 < errors["Ascending"] < -0.17


def test_the_shipped_datasets_hold_what_the_derivations_give() -> None:
    for folder in (CAMARGO_DIR, REZNICK_DIR):
        meta = yaml.safe_load((folder / "dataset.yaml").read_text())
        data = load_dataset(folder)
        for name, cond in meta["conditions"].items():
            c = data.curves[name]
            measured_force = name not in data.derived_forces
            stance = (stance_pct_from_force(c.grf_vertical_bw) if measured_force
                      else stance_pct_from_moment(c.moment_Nm_per_kg))
            assert abs(cond["stance_pct"] - stance) < 0.006, (folder.name, name)
            if not name.startswith("stairs_"):
                assert abs(cond["stride_time_s"] - stride_time_from_stance(cond["stance_pct"])) < 0.002
                assert abs(cond["stride_time_sd_s"] - STRIDE_TIME_CV * cond["stride_time_s"]) < 0.001
    bovi = read_meta(BOVI_DIR).conditions
    camargo = read_meta(CAMARGO_DIR).conditions
    assert camargo["stairs_ascent"].stride_time_s == round(bovi["Ascending"].stride_time_s, 4)
    assert camargo["stairs_descent"].stride_time_s == round(bovi["Descending"].stride_time_s, 4)


def test_the_derived_vertical_force_against_measured_ones() -> None:
    """Where the vGRF is known, the level template warped to the stance: 0.074 BW RMS from
    Camargo's level walking and 0.071 from Bovi's toe walking; 0.13-0.14 from stairs and from
    Reznick's treadmill speed changes (flatter peaks, 0.96 BW). Its stance ends within 4
    points of the measured force's (Bovi's stair ascent: 68.9 against 72.7 %)."""
    bovi = load_dataset(BOVI_DIR).curves
    cases = [
        (load_dataset(CAMARGO_DIR).curves["level"], 0.08), (bovi["Toe"], 0.08),
        (load_dataset(REZNICK_DIR).curves["speed_change"], 0.15), (bovi["Ascending"], 0.15),
        (bovi["Descending"], 0.15),
    ]
    for c, tolerance in cases:
        fz, _, _ = derive_forces(c.moment_Nm_per_kg, c.stance_pct, 0.26, 0.22)
        assert np.sqrt(np.mean((fz - c.grf_vertical_bw) ** 2)) < tolerance
        assert abs(stance_pct_from_force(fz) - stance_pct_from_force(c.grf_vertical_bw)) < 4.0
