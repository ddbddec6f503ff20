"""Convert the pooled mode means of Camargo et al. 2021 and Reznick et al. 2021 (as
LocoHub publishes them, resampled to 101 points) into the gait dataset format, the stance
fraction and stride time derived by `envs.gait_derive` (docs/gait-datasets.md).

    python scripts/import_locomotion_modes.py --camargo DIR --reznick DIR

DIR: the folders holding ankle_angle_deg.csv, ankle_angle_sd_deg.csv,
ankle_moment_Nm_per_kg.csv, ankle_moment_sd_Nm_per_kg.csv and vgrf_BW.csv. Writes
envs/data/gait/camargo2021/ and envs/data/gait/reznick2021/.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import yaml

from envs.gait_dataset import BOVI_DIR, read_meta
from envs.gait_derive import (
    STRIDE_TIME_CV,
    stance_pct_from_force,
    stance_pct_from_moment,
    stride_time_from_stance,
)

OUT = Path(__file__).resolve().parent.parent / "envs" / "data" / "gait"
CAMARGO_COLUMNS = {  # our condition: its column in the source files
    "level": "level_walking",
    "ramp_ascent": "incline_walking_pooled",
    "ramp_descent": "decline_walking_pooled",
    "stairs_ascent": "stair_ascent_pooled",
    "stairs_descent": "stair_descent_pooled",
    "transition": "transition_pooled",
}
# Stairs take the stride time Bovi et al. 2011 measured on stairs: the swing rule, fed
# Camargo's stair stance (59 and 51 %), gives 1.0 and 0.85 s against Bovi's 1.67 and 1.38 s.
BOVI_STAIRS = {"stairs_ascent": "Ascending", "stairs_descent": "Descending"}
CAMARGO_SOURCE = (
    "J. Camargo, A. Ramanathan, W. Flanagan, A. Young (2021). A comprehensive, open-source dataset of "
    "lower limb biomechanics in multiple conditions of stairs, ramps, and level-ground ambulation and "
    "transitions. J. Biomech. 119:110320, doi:10.1016/j.jbiomech.2021.110320 "
    "(data: doi:10.17632/x78gzbp7n4.3, gwtkr3hv7r.3, svzfpxr3fy.3). "
    "Pooled mean and SD over 15 subjects' means (13 for transitions), "
    "phase-normalised by LocoHub (github.com/jmontp/LocoHub, docs/datasets/aggregate_previews/gt21/)."
)
REZNICK_SOURCE = (
    "E. Reznick, K.R. Embry, R. Neuman, E. Bolivar-Nieto, N.P. Fey, R.D. Gregg (2021). Lower-limb "
    "kinematics and kinetics during continuously varying human locomotion. Sci. Data 8:282, "
    "doi:10.1038/s41597-021-01057-9. Accelerating and decelerating treadmill strides pooled over rates "
    "and inclines, 10 subjects, phase-normalised by LocoHub (github.com/jmontp/LocoHub, "
    "docs/datasets/aggregate_previews/um21/transition_70dd37c1.json)."
)


def read(folder: Path, name: str) -> dict[str, np.ndarray]:
    data = np.genfromtxt(folder / name, delimiter=",", names=True)
    return {n: np.asarray(data[n], dtype=float) for n in data.dtype.names}


def write_condition(out: Path, name: str, columns: dict[str, np.ndarray]) -> None:
    header = ",".join(columns)
    rows = np.column_stack(list(columns.values()))
    np.savetxt(out / f"{name}.csv", rows, delimiter=",", header=header, comments="", fmt="%.5f")


def convert(source: Path, out: Path, columns: dict[str, str], grf: dict[str, str], meta: dict) -> None:
    angle, angle_sd = read(source, "ankle_angle_deg.csv"), read(source, "ankle_angle_sd_deg.csv")
    moment = read(source, "ankle_moment_Nm_per_kg.csv")
    moment_sd = read(source, "ankle_moment_sd_Nm_per_kg.csv")
    vgrf = read(source, "vgrf_BW.csv")
    out.mkdir(parents=True, exist_ok=True)
    bovi = read_meta(BOVI_DIR).conditions
    conditions = {}
    for name, col in columns.items():
        curves = {
            "gait_pct": angle["gait_pct"],
            "ankle_angle_deg": angle[col], "ankle_angle_deg_sd": angle_sd[col],
            "ankle_moment_Nm_per_kg": moment[col], "ankle_moment_Nm_per_kg_sd": moment_sd[col],
        }
        if name in grf:
            curves["grf_vertical_bw"] = vgrf[f"{grf[name]}_mean"]
            curves["grf_vertical_bw_sd"] = vgrf[f"{grf[name]}_sd"]
        write_condition(out, name, curves)
        pct = angle["gait_pct"]
        if name in grf:
            stance, stance_how = stance_pct_from_force(curves["grf_vertical_bw"], pct), "the force"
        else:
            stance, stance_how = stance_pct_from_moment(moment[col], pct), "the moment"
        if name in BOVI_STAIRS:
            measured = bovi[BOVI_STAIRS[name]]
            stride, stride_sd = measured.stride_time_s, measured.stride_time_sd_s
            how = f"stride time Bovi's {BOVI_STAIRS[name]} (measured)"
        else:
            stride = stride_time_from_stance(stance)
            stride_sd = STRIDE_TIME_CV * stride
            how = "stride time from the swing rule"
        conditions[name] = {
            "file": f"{name}.csv", "stride_time_s": round(stride, 4), "stride_time_sd_s": round(stride_sd, 4),
            "stance_pct": round(stance, 2),
            "description": f"{col}; stance from {stance_how}, {how} (docs/gait-datasets.md)",
        }
    text = yaml.safe_dump({**meta, "conditions": conditions}, sort_keys=False, width=100)
    head = "# Written by scripts/import_locomotion_modes.py; derived values: docs/gait-datasets.md\n"
    (out / "dataset.yaml").write_text(head + text)


def main() -> None:
    raw = argparse.RawDescriptionHelpFormatter
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=raw)
    parser.add_argument("--camargo", type=Path, required=True)
    parser.add_argument("--reznick", type=Path, required=True)
    args = parser.parse_args()
    convert(args.camargo, OUT / "camargo2021", CAMARGO_COLUMNS, {"level": "level_walking"}, {
        "name": "camargo2021-pooled-modes", "source": CAMARGO_SOURCE,
        "licence": "CC-BY-4.0 (the Mendeley Data records); attribute Camargo et al., acknowledge LocoHub",
        # not in the source (LocoHub's previews hold no masses); the curves are per kg, so only
        # a curve given in N or N m would read it
        "body_mass_kg": 75.0,
    })
    convert(args.reznick, OUT / "reznick2021", {"speed_change": "walk_speed_transition_pooled"},
            {"speed_change": "walk_speed_transition_pooled"}, {
        "name": "reznick2021-speed-transitions", "source": REZNICK_SOURCE,
        "licence": "open-access data descriptor (Sci. Data); the data record's licence was not checked "
        "(expected CC-BY-4.0); acknowledge LocoHub",
        "body_mass_kg": 74.6,  # mean of the 10 subjects (53.7-87.0 kg)
        "height_m": 1.72,  # mean of the 10 subjects (1.62-1.90 m)
    })


if __name__ == "__main__":
    main()
