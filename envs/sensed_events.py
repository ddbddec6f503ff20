"""Gait events from the sensed plantar forces, and their truth in the simulator.

The four events of a stance, as the prototype detects them (`EventDetector`, step by step, for
n ankles): the heel strike is the phase estimator's (`envs.phase`: the total force rising past
`contact_N`, timed between control steps); then the stance classifier's labels
(`sensing.stance`, debounced as configured) give foot-flat (the first label past heel-strike:
the forefoot carries at least `heel_strike_max_fore_share` of the load), heel-off (the first
toe-off label: the rearfoot carries less than 1 - `dorsiflexion_max_fore_share`) and toe-off
(the first no-contact step), each at the control step that first shows it. A stride closes at
the next heel strike, with what the mode-aware controller reads of it (`StrideFeatures`).

The simulator's truth (`true_events`): the heel strike at 0 % of the stride, toe-off at its
stance %, foot-flat where the true forefoot force first rises past `TRUE_CONTACT_N` and
heel-off where the true rearfoot force then falls below it, each interpolated between control
steps. `match_strides` pairs every true stride with the detected heel strike nearest its own
(detected strikes left over are false strikes).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from envs.env_config import PhaseEstimateConfig
from envs.phase import PhaseEstimator
from sensing.sensing_config import StanceConfig
from sensing.stance import Stance, StanceTracker

EVENTS = ("heel_strike", "foot_flat", "heel_off", "toe_off")
HS, FF, HO, TO = range(4)
# A module bears load in the simulator's truth above this force (N): well below any sensed
# threshold, so the truth is the onset itself (the curves rise from exactly zero).
TRUE_CONTACT_N = 1.0
# A detected strike counts for a true one within this share of the true stride's duration.
MATCH_FRACTION = 0.3


@dataclass
class StrideFeatures:
    """One detected stride, from what the prototype senses (times in s, NaN: not seen)."""

    events_s: np.ndarray  # (4,) EVENTS
    period_s: float  # strike to next strike
    theta_strike_deg: float
    theta_foot_flat_deg: float  # at the foot-flat step
    peak_rear_N: float
    peak_fore_N: float
    fore_share_at_strike: float  # the forefoot's share of the load at the strike's step

    @property
    def stance_s(self) -> float:
        return float(self.events_s[TO] - self.events_s[HS])


@dataclass
class _Open:
    """The stride being walked by one ankle (after a detected strike)."""

    events_s: np.ndarray = field(default_factory=lambda: np.full(4, np.nan))
    theta_strike_deg: float = np.nan
    theta_foot_flat_deg: float = np.nan
    peak_rear_N: float = 0.0
    peak_fore_N: float = 0.0
    fore_share_at_strike: float = np.nan
    unloaded: bool = False  # toe-off seen: later labels belong to no stance of this stride


class EventDetector:
    """Heel strike, foot-flat, heel-off and toe-off of n ankles from their sensed forces, one
    control step at a time (module doc); `strides[i]` lists ankle i's closed strides."""

    def __init__(self, stance: StanceConfig, phase: PhaseEstimateConfig) -> None:
        self.stance_cfg, self.phase_cfg = stance, phase
        self.estimator = PhaseEstimator(phase)
        self.reset(1)

    def reset(self, n_envs: int) -> None:
        self.estimator.reset(n_envs)
        self.trackers = [StanceTracker(self.stance_cfg) for _ in range(n_envs)]
        self.open: list[_Open | None] = [None] * n_envs
        self.strides: list[list[StrideFeatures]] = [[] for _ in range(n_envs)]
        self.strikes_s: list[list[float]] = [[] for _ in range(n_envs)]
        self.codes = np.zeros(n_envs, dtype=np.int64)
        self._seen = np.zeros(n_envs, dtype=np.int64)

    def update(
        self, time_s: np.ndarray, rear_N: np.ndarray, fore_N: np.ndarray, theta_deg: np.ndarray
    ) -> np.ndarray:
        """Feed one step's sensed forces and angles; returns the phase estimate (%, NaN before
        the first strike). Closed strides are appended to `strides`."""
        phase = self.estimator.update(time_s, rear_N, fore_N)
        strikes = self.estimator.strikes
        last = self.estimator.last_strike_s
        for i in range(len(self.trackers)):
            r, f, t = float(rear_N[i]), float(fore_N[i]), float(time_s[i])
            code = self.trackers[i].update(r, f)
            self.codes[i] = code
            if strikes[i] > self._seen[i]:
                self._seen[i] = strikes[i]
                self._strike(i, float(last[i]), float(theta_deg[i]), r, f)
            s = self.open[i]
            if s is None or s.unloaded:
                continue
            s.peak_rear_N, s.peak_fore_N = max(s.peak_rear_N, r), max(s.peak_fore_N, f)
            if code >= Stance.FOOT_FLAT and np.isnan(s.events_s[FF]):
                s.events_s[FF], s.theta_foot_flat_deg = t, float(theta_deg[i])
            if code == Stance.TOE_OFF and np.isnan(s.events_s[HO]):
                s.events_s[HO] = t
            if code == Stance.NO_CONTACT:
                s.events_s[TO], s.unloaded = t, True
        return phase

    def _strike(self, i: int, strike_s: float, theta_deg: float, rear_N: float, fore_N: float) -> None:
        previous = self.open[i]
        if previous is not None:
            self.strides[i].append(StrideFeatures(
                previous.events_s, strike_s - float(previous.events_s[HS]), previous.theta_strike_deg,
                previous.theta_foot_flat_deg, previous.peak_rear_N, previous.peak_fore_N,
                previous.fore_share_at_strike,
            ))
        s = _Open()
        s.events_s[HS], s.theta_strike_deg = strike_s, theta_deg
        total = max(rear_N, 0.0) + max(fore_N, 0.0)
        s.fore_share_at_strike = max(fore_N, 0.0) / total if total > 0 else np.nan
        self.open[i] = s
        self.strikes_s[i].append(strike_s)

    def detected_events(self, i: int) -> np.ndarray:
        """(strides, 4) event times of ankle i's closed strides, then its open one."""
        rows = [s.events_s for s in self.strides[i]]
        if self.open[i] is not None:
            rows.append(self.open[i].events_s)
        return np.array(rows).reshape(-1, 4)


def _crossing_s(time_s: np.ndarray, value: np.ndarray, level: float, rising: bool) -> float:
    """The first time `value` crosses `level` upward (or downward), linearly between samples;
    NaN if it never does. A first sample already past the level counts as its own time."""
    past = value > level if rising else value < level
    k = int(np.argmax(past)) if past.any() else -1
    if k < 0:
        return np.nan
    if k == 0:
        return float(time_s[0])
    v0, v1 = value[k - 1], value[k]
    return float(time_s[k - 1] + (level - v0) / (v1 - v0) * (time_s[k] - time_s[k - 1]))


def true_events(
    time_s: np.ndarray, stride: np.ndarray, gait_pct: np.ndarray, stance_pct: np.ndarray,
    rear_N: np.ndarray, fore_N: np.ndarray,
) -> np.ndarray:
    """(strides, 4) true event times of one ankle's recorded run: per control step its time,
    stride index, gait % and true module forces; `stance_pct` per stride."""
    out = np.full((int(stride.max()) + 1, 4), np.nan)
    for k in range(out.shape[0]):
        rows = np.flatnonzero(stride == k)
        if rows.size < 2:
            continue
        t, pct = time_s[rows], gait_pct[rows]
        slope_s = (t[-1] - t[0]) / (pct[-1] - pct[0])  # s per % of this stride
        out[k, HS] = t[0] - pct[0] * slope_s
        out[k, TO] = out[k, HS] + stance_pct[k] * slope_s
        stance = rows[pct <= stance_pct[k]]
        out[k, FF] = _crossing_s(time_s[stance], fore_N[stance], TRUE_CONTACT_N, rising=True)
        after = stance[time_s[stance] >= out[k, FF]] if np.isfinite(out[k, FF]) else stance[:0]
        if after.size:
            out[k, HO] = _crossing_s(time_s[after], rear_N[after], TRUE_CONTACT_N, rising=False)
    return out


def match_strides(true_s: np.ndarray, detected_s: np.ndarray, period_s: np.ndarray) -> np.ndarray:
    """For each true stride, the index of the detected stride whose heel strike is nearest its
    own within MATCH_FRACTION of its period (-1: missed); each detected stride serves one."""
    match = np.full(true_s.shape[0], -1, dtype=np.int64)
    if detected_s.shape[0] == 0:
        return match
    taken = np.zeros(detected_s.shape[0], dtype=bool)
    for k in range(true_s.shape[0]):
        gap = np.abs(detected_s[:, HS] - true_s[k, HS])
        gap[taken] = np.inf
        j = int(np.argmin(gap))
        if gap[j] <= MATCH_FRACTION * period_s[k]:
            match[k], taken[j] = j, True
    return match


def phase_error_pct(estimate_pct: np.ndarray, true_pct: np.ndarray) -> np.ndarray:
    """Estimate minus truth on the cycle's circle, in -50..50 % (NaN where not estimated)."""
    return (np.asarray(estimate_pct) - np.asarray(true_pct) + 50.0) % 100.0 - 50.0


def timing_summary(errors_s: np.ndarray) -> dict[str, float]:
    """Median and 95th percentile of |error| and the median signed error (ms), and the count
    (NaN errors, missed events, are counted apart)."""
    e = np.asarray(errors_s, dtype=float)
    seen = e[np.isfinite(e)] * 1e3
    if seen.size == 0:
        return {"median_abs_ms": np.nan, "p95_abs_ms": np.nan, "bias_ms": np.nan, "n": 0,
                "missed": int(e.size)}
    return {
        "median_abs_ms": float(np.median(np.abs(seen))),
        "p95_abs_ms": float(np.percentile(np.abs(seen), 95)),
        "bias_ms": float(np.median(seen)),
        "n": int(seen.size),
        "missed": int(e.size - seen.size),
    }
