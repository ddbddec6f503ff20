"""Gait phase from the sensed plantar forces: what the prototype knows of its gait cycle.

A heel strike is the total sensed force rising past a threshold (intervals shorter than a
minimum stride time are bounces and ignored), timed where the line between the two control
steps' totals crosses the threshold (`strike_timing: interpolated`), or at the step that first
read it (`step`, up to one control step late: about 0.9 % of the stride at 100 Hz); the
stride time is the mean of the last few strike-to-strike intervals (the configured initial
value until one is seen). The phase is the time since the last strike over that estimate, in
% of the gait cycle, held below 100 % until the next strike, and NaN before the first strike.

One compiled home for the estimator: the observation builder (env, compare, deploy) and the
`feedforward:sensed` controller (`PhaseEstimator` below, n ankles' rows stepped together) call
`phase_update` on one ankle's state row, laid out as PH_* (then `strides_averaged` intervals, newest first).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from envs.env_config import PhaseEstimateConfig
from envs.kernel_args import BoundKernel, BoundRecords
from sensing.stance import foot_loaded

# Layout of one ankle's estimator state row; the intervals (s, NaN: not yet seen) follow.
PH_LAST_STRIKE_S, PH_LOADED, PH_STRIKES, PH_PREV_TIME_S, PH_PREV_TOTAL_N, PH_INTERVALS = range(6)
MAX_PHASE_PCT = 99.99


class PhaseParams(NamedTuple):
    """The estimator's settings as the compiled code reads them."""

    heel_strike_N: float
    min_stride_time_s: float
    initial_stride_time_s: float
    strides_averaged: int
    interpolate_strike: bool


def phase_params(cfg: PhaseEstimateConfig) -> PhaseParams:
    """The configuration as the estimator's parameter record."""
    return PhaseParams(
        heel_strike_N=float(cfg.heel_strike_N),
        min_stride_time_s=float(cfg.min_stride_time_s),
        initial_stride_time_s=float(cfg.initial_stride_time_s),
        strides_averaged=int(cfg.strides_averaged),
        interpolate_strike=cfg.strike_timing == "interpolated",
    )


def phase_state_width(cfg: PhaseEstimateConfig) -> int:
    """Length of one ankle's estimator state row."""
    return PH_INTERVALS + cfg.strides_averaged


@njit(cache=True)
def phase_reset(row: np.ndarray) -> None:
    """Forget every strike: no strike seen, foot unloaded."""
    row[:] = np.nan
    row[PH_LOADED] = 0.0
    row[PH_STRIKES] = 0.0


@njit(cache=True)
def stride_time_estimate_s(row: np.ndarray, p: PhaseParams) -> float:
    """Mean of the intervals seen so far (the configured initial value before any)."""
    total, count = 0.0, 0
    for j in range(PH_INTERVALS, PH_INTERVALS + p.strides_averaged):
        if math.isfinite(row[j]):
            total += row[j]
            count += 1
    return total / count if count > 0 else p.initial_stride_time_s


@njit(cache=True)
def strike_time_s(row: np.ndarray, time_s: float, total_N: float, p: PhaseParams) -> float:
    """When the total force crossed the threshold: linearly between the previous step and this
    one when interpolating (and the previous step was seen), else this step."""
    prev_s, prev_N = row[PH_PREV_TIME_S], row[PH_PREV_TOTAL_N]
    if not (p.interpolate_strike and math.isfinite(prev_s) and total_N > prev_N):
        return time_s
    # in [0, 1] on a rising edge (the previous step read below the threshold, this one at or
    # above it); the clamp only guards a caller that passes another edge
    fraction_before = (total_N - p.heel_strike_N) / (total_N - prev_N)
    return time_s - min(max(fraction_before, 0.0), 1.0) * (time_s - prev_s)


@njit(cache=True)
def phase_update(
    row: np.ndarray, time_s: float, rear_N: float, fore_N: float, p: PhaseParams
) -> tuple[float, float]:
    """Feed one control step's sensed forces; returns the phase in % (NaN before the first
    strike) and the stride-time estimate in s."""
    loaded = foot_loaded(rear_N, fore_N, p.heel_strike_N)  # the one detector (sensing.stance)
    rising = loaded and row[PH_LOADED] == 0.0
    row[PH_LOADED] = 1.0 if loaded else 0.0
    total_N = rear_N + fore_N
    if rising:
        struck_s = strike_time_s(row, time_s, total_N, p)
        last = row[PH_LAST_STRIKE_S]
        since = struck_s - last
        if not since < p.min_stride_time_s:  # NaN (no strike yet) passes
            if math.isfinite(last):
                for j in range(PH_INTERVALS + p.strides_averaged - 1, PH_INTERVALS, -1):
                    row[j] = row[j - 1]
                row[PH_INTERVALS] = since
            row[PH_LAST_STRIKE_S] = struck_s
            row[PH_STRIKES] += 1.0
    row[PH_PREV_TIME_S] = time_s
    row[PH_PREV_TOTAL_N] = total_N
    stride_s = stride_time_estimate_s(row, p)
    phase = 100.0 * (time_s - row[PH_LAST_STRIKE_S]) / stride_s
    return (min(phase, MAX_PHASE_PCT) if math.isfinite(phase) else np.nan), stride_s


@njit(cache=True)
def _update_rows(time_s: np.ndarray, rear_N: np.ndarray, fore_N: np.ndarray, bound: BoundRecords) -> None:
    """One step of every ankle's estimator; `bound`: state, PhaseParams, phase_pct, stride_s."""
    state, p, phase_pct, stride_s = bound.records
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
