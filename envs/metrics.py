"""Per-stride metrics of a trajectory, named as in summary.json and results.csv."""

from __future__ import annotations

import numpy as np

EARLY_MID_STANCE_PCT = (10.0, 55.0)
METRIC_NAMES = (
    "rmse_10_55_deg",
    "rmse_stance_deg",
    "peak_dorsiflexion_deg",
    "peak_dorsiflexion_pct",
    "end_stop_hits",
    "servo_travel_deg",
    "damper_energy_J",
)


def _rmse(error: np.ndarray) -> float:
    return float(np.sqrt(np.mean(error**2))) if error.size else float("nan")


def stride_metrics(
    gait_pct: np.ndarray,
    theta_deg: np.ndarray,
    theta_ref_deg: np.ndarray,
    stance_pct: float,
    end_stop_hits: float,
    servo_travel_deg: float,
    damper_energy_J: float,
) -> dict[str, float]:
    """Metrics of one stride sampled at the control rate (arrays over that stride's steps)."""
    error = theta_deg - theta_ref_deg
    lo, hi = EARLY_MID_STANCE_PCT
    early_mid = (gait_pct >= lo) & (gait_pct <= hi)
    stance = gait_pct <= stance_pct
    k_peak = int(np.argmax(np.where(stance, theta_deg, -np.inf)))
    return {
        "rmse_10_55_deg": _rmse(error[early_mid]),
        "rmse_stance_deg": _rmse(error[stance]),
        "peak_dorsiflexion_deg": float(theta_deg[k_peak]),
        "peak_dorsiflexion_pct": float(gait_pct[k_peak]),
        "end_stop_hits": float(end_stop_hits),
        "servo_travel_deg": float(servo_travel_deg),
        "damper_energy_J": float(damper_energy_J),
    }
