"""The share of a baseline's gap to the oracle that a controller closes: `ankle compare`'s
"gap closed" column and seed summaries, and the sweep's `gap_closed` objective."""

from __future__ import annotations

import numpy as np

# Where the baseline's gap to the oracle is smaller than this, the baseline is at the oracle
# already and a share of that gap means nothing (it read -493157 % once, on nominal).
MIN_GAP_TO_ORACLE_DEG = 0.05


def gap_closed(
    policy_rmse: float | np.ndarray, baseline_rmse: float, oracle_rmse: float
) -> float | np.ndarray | None:
    """(baseline - policy) / (baseline - oracle), 1 at the oracle and 0 at the baseline; None
    where the gap is below MIN_GAP_TO_ORACLE_DEG. `policy_rmse` may be an array of scores."""
    gap = baseline_rmse - oracle_rmse
    if gap <= MIN_GAP_TO_ORACLE_DEG:
        return None
    return (baseline_rmse - policy_rmse) / gap
