"""Per-stride metrics of a trajectory, named as in summary.json and results.csv.

Walks (envs/walks.py) score each stride against its own mode's reference: level walking over
10-55 % of the cycle, every other mode over the same share of its own stance (10-55 % of a
62 % stance scaled to the mode's: `mode_window_pct`, docs/walks.md).
"""

from __future__ import annotations

import numpy as np

from envs.walks import NOT_A_WALK, STRIDE_LABELS

EARLY_MID_STANCE_PCT = (10.0, 55.0)
# The stance of level walking at a self-selected speed (Bovi et al. 2011 Natural 62.6 %,
# Camargo et al. 2021 61.7 %) that the 10-55 % window belongs to.
LEVEL_STANCE_PCT = 62.0
# The loading response: heel strike to the other foot's toe-off (Perry: 0-12 % of the cycle),
# where a too-soft damper lets the foot slap down.
LOADING_RESPONSE_PCT = 12.0
LEVEL_LABELS = (NOT_A_WALK, STRIDE_LABELS.index("level"), STRIDE_LABELS.index("speed_change"))
METRIC_NAMES = (
    "rmse_10_55_deg",
    "rmse_stance_deg",
    "peak_dorsiflexion_deg",
    "peak_dorsiflexion_pct",
    "end_stop_hits",
    "servo_travel_deg",
    "damper_energy_J",
    "rmse_mode_deg",
    "foot_slap_deg_s",
)


def _rmse(error: np.ndarray) -> float:
    return float(np.sqrt(np.mean(error**2))) if error.size else float("nan")


def mode_window_pct(label: int, stance_pct: float) -> tuple[float, float]:
    """The part of the cycle (%) a stride of this label is scored over: 10-55 % for level
    walking (and strides of no walk), else the same share of the stride's own stance."""
    lo, hi = EARLY_MID_STANCE_PCT
    if label in LEVEL_LABELS:
        return lo, hi
    scale = stance_pct / LEVEL_STANCE_PCT
    return lo * scale, hi * scale


def stride_metrics(
    gait_pct: np.ndarray,
    theta_deg: np.ndarray,
    theta_ref_deg: np.ndarray,
    stance_pct: float,
    end_stop_hits: float,
    servo_travel_deg: float,
    damper_energy_J: float,
    theta_dot_deg_s: np.ndarray | None = None,
    label: int = NOT_A_WALK,
) -> dict[str, float]:
    """Metrics of one stride sampled at the control rate (arrays over that stride's steps);
    `label` (envs.walks.STRIDE_LABELS) chooses the window of rmse_mode_deg. The foot slap is
    the fastest plantarflexion (deg/s, 0 if none) in the loading response."""
    error = theta_deg - theta_ref_deg
    lo, hi = EARLY_MID_STANCE_PCT
    early_mid = (gait_pct >= lo) & (gait_pct <= hi)
    stance = gait_pct <= stance_pct
    k_peak = int(np.argmax(np.where(stance, theta_deg, -np.inf)))
    mode_lo, mode_hi = mode_window_pct(label, stance_pct)
    in_mode = (gait_pct >= mode_lo) & (gait_pct <= mode_hi)
    loading = gait_pct <= LOADING_RESPONSE_PCT
    slap = float("nan")
    if theta_dot_deg_s is not None and loading.any():
        slap = float(max(0.0, -np.min(theta_dot_deg_s[loading])))
    return {
        "rmse_10_55_deg": _rmse(error[early_mid]),
        "rmse_stance_deg": _rmse(error[stance]),
        "peak_dorsiflexion_deg": float(theta_deg[k_peak]),
        "peak_dorsiflexion_pct": float(gait_pct[k_peak]),
        "end_stop_hits": float(end_stop_hits),
        "servo_travel_deg": float(servo_travel_deg),
        "damper_energy_J": float(damper_energy_J),
        "rmse_mode_deg": _rmse(error[in_mode]),
        "foot_slap_deg_s": slap,
    }
