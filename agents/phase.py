"""Gait phase of n ankles from their sensed forces, for the `feedforward:sensed` controller.

The estimator itself is `envs.phase` (compiled, shared with the environment's observation and
residual action); this class keeps n ankles' state rows and steps them together.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from envs.config import PhaseEstimateConfig
from envs.kernel_args import BoundKernel
from envs.phase import (
    PH_INTERVALS,
    PH_LAST_STRIKE_S,
    PH_STRIKES,
    PhaseParams,
    phase_params,
    phase_reset,
    phase_state_width,
    phase_update,
)


@njit(cache=True)
def _update_rows(
    time_s: np.ndarray, rear_N: np.ndarray, fore_N: np.ndarray, state: np.ndarray, p: PhaseParams,
    phase_pct: np.ndarray, stride_s: np.ndarray,
) -> None:
    for i in range(state.shape[0]):
        phase_pct[i], stride_s[i] = phase_update(state[i], time_s[i], rear_N[i], fore_N[i], p)


class PhaseEstimator:
    """Phase (% gait cycle) of n ankles from their sensed forces, one control step at a time."""

    def __init__(self, cfg: PhaseEstimateConfig) -> None:
        self.cfg = cfg
        self.params = phase_params(cfg)
        self._kernel = BoundKernel(_update_rows)
        self.reset(1)

    def reset(self, n_envs: int) -> None:
        """Forget every ankle's strikes (before each run)."""
        self.state = np.zeros((n_envs, phase_state_width(self.cfg)))
        for row in self.state:
            phase_reset(row)
        self.phase_pct = np.full(n_envs, np.nan)
        self.stride_s = np.full(n_envs, self.cfg.initial_stride_time_s)
        self._kernel.bind(self.state, self.params, self.phase_pct, self.stride_s)

    @property
    def stride_time_s(self) -> np.ndarray:
        """The running stride-time estimate (the configured initial value until one interval)."""
        return self.stride_s.copy()

    @property
    def last_strike_s(self) -> np.ndarray:
        return self.state[:, PH_LAST_STRIKE_S].copy()

    @property
    def strikes(self) -> np.ndarray:
        return self.state[:, PH_STRIKES].astype(np.int64)

    @property
    def intervals_s(self) -> np.ndarray:
        return self.state[:, PH_INTERVALS:].copy()

    def update(self, time_s: np.ndarray, rear_N: np.ndarray, fore_N: np.ndarray) -> np.ndarray:
        """Feed one step's sensed forces; returns the phase in % (NaN before the first strike)."""
        self._kernel(
            np.ascontiguousarray(time_s, dtype=float), np.ascontiguousarray(rear_N, dtype=float),
            np.ascontiguousarray(fore_N, dtype=float),
        )
        return self.phase_pct.copy()
