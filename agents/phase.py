"""Gait phase from the sensed plantar forces: what the prototype knows of its gait cycle.

A heel strike is the total sensed force rising past a threshold (intervals shorter than a
minimum stride time are bounces and ignored); the stride time is the mean of the last few
strike-to-strike intervals. The phase is the time since the last strike over that estimate,
in % of the gait cycle, held below 100 % until the next strike.
"""

from __future__ import annotations

import numpy as np

from agents.config import PhaseEstimateConfig


class PhaseEstimator:
    """Phase (% gait cycle) of n ankles from their sensed forces, one control step at a time."""

    def __init__(self, cfg: PhaseEstimateConfig) -> None:
        self.cfg = cfg
        self.reset(1)

    def reset(self, n_envs: int) -> None:
        self.last_strike_s = np.full(n_envs, np.nan)
        self.loaded = np.zeros(n_envs, dtype=bool)
        self.intervals_s = np.full((n_envs, self.cfg.strides_averaged), np.nan)
        self.strikes = np.zeros(n_envs, dtype=np.int64)

    @property
    def stride_time_s(self) -> np.ndarray:
        """The running stride-time estimate (the configured initial value until one interval)."""
        seen = np.isfinite(self.intervals_s)
        total = np.where(seen, self.intervals_s, 0.0).sum(axis=1)
        count = seen.sum(axis=1)
        return np.where(count > 0, total / np.maximum(count, 1), self.cfg.initial_stride_time_s)

    def update(self, time_s: np.ndarray, rear_N: np.ndarray, fore_N: np.ndarray) -> np.ndarray:
        """Feed one step's sensed forces; returns the phase in % (NaN before the first strike)."""
        loaded = rear_N + fore_N >= self.cfg.heel_strike_N
        rising = loaded & ~self.loaded
        self.loaded = loaded
        since = time_s - self.last_strike_s
        strike = rising & ~(since < self.cfg.min_stride_time_s)  # NaN (no strike yet) passes
        for i in np.flatnonzero(strike):
            if np.isfinite(self.last_strike_s[i]):
                self.intervals_s[i] = np.roll(self.intervals_s[i], 1)
                self.intervals_s[i, 0] = since[i]
            self.last_strike_s[i] = time_s[i]
            self.strikes[i] += 1
        phase = 100.0 * (time_s - self.last_strike_s) / self.stride_time_s
        return np.minimum(phase, 99.99)
