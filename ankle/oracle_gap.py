"""The share of a baseline's gap to the oracle that a controller closes: `ankle compare`'s
"gap closed" column and seed summaries, and the sweep's `gap_closed` objective."""

from __future__ import annotations

import numpy as np

# Where the baseline's gap to the oracle is smaller than this, the baseline is at the oracle
# already and a share of that gap means nothing (it read -493157 % once, on nominal).
MIN_GAP_TO_ORACLE_DEG = 0.05


def share_of_gap(policy_gap_deg: float | np.ndarray, baseline_gap_deg: float) -> float | np.ndarray | None:
    """1 - policy gap / baseline gap (each a gap to the oracle): 1 at the oracle, 0 at the
    baseline; None where the baseline's gap is below MIN_GAP_TO_ORACLE_DEG."""
    if baseline_gap_deg <= MIN_GAP_TO_ORACLE_DEG:
        return None
    return 1.0 - policy_gap_deg / baseline_gap_deg


def gap_closed(
    policy_rmse: float | np.ndarray, baseline_rmse: float, oracle_rmse: float
) -> float | np.ndarray | None:
    """`share_of_gap` from RMSEs: (baseline - policy) / (baseline - oracle). `policy_rmse` may
    be an array of scores."""
    return share_of_gap(policy_rmse - oracle_rmse, baseline_rmse - oracle_rmse)


def gap_closed_where_defined(
    policy_rmse: np.ndarray, baseline_rmse: np.ndarray, oracle_rmse: np.ndarray
) -> np.ndarray:
    """`gap_closed` element by element (e.g. over bootstrap draws of the subjects): NaN where
    the baseline's gap is below MIN_GAP_TO_ORACLE_DEG."""
    baseline_gap = np.asarray(baseline_rmse) - np.asarray(oracle_rmse)
    defined = np.where(baseline_gap > MIN_GAP_TO_ORACLE_DEG, baseline_gap, np.nan)
    return 1.0 - (np.asarray(policy_rmse) - np.asarray(oracle_rmse)) / defined
