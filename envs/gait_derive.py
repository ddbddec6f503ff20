"""What a gait dataset's published curves leave out, derived from what they hold.

The pooled mode means of Camargo et al. 2021 (ramps, stairs, transitions) and Reznick et al.
2021 (speed changes) give the ankle angle and moment over the gait cycle but neither a stride
time nor, mostly, a stance fraction or a vertical force. docs/gait-datasets.md states each
rule and how far it lands from the modes where the value was measured (tests/test_gait_derive.py
checks the same numbers):

- stance fraction: where a vertical force is given, its first drop below `STANCE_FORCE_BW`
  after loading; otherwise where the plantarflexor moment, after its push-off peak, first falls
  below `STANCE_MOMENT_FRACTION` of that peak (the moment of a foot off the ground is zero);
- stride time: the swing lasts about the same in every mode, so T = SWING_S / (1 - stance);
- vertical force: `envs.gait_dataset.derive_forces` (the level-walking shape warped to the
  condition's stance).
"""

from __future__ import annotations

import numpy as np

# Share of the push-off peak below which the moment counts as off the ground: the value whose
# stance is closest, on average, to the ten modes with a measured stance (docs/gait-datasets.md).
STANCE_MOMENT_FRACTION = 0.10
# Vertical force (body weights) below which the foot is off the ground (LocoHub's 5 % BW).
STANCE_FORCE_BW = 0.05
# Median swing duration over Bovi et al. 2011's nine tasks (stride time x (1 - stance)), 0.35
# (fast walking) to 0.52 s (stair ascent).
SWING_S = 0.414
# Stride-to-stride SD of the stride time as a share of it: Bovi's Natural walking (0.0956 s of
# 1.101 s), for modes whose source gives no SD.
STRIDE_TIME_CV = 0.087


def stance_pct_from_moment(moment_Nm_per_kg: np.ndarray, pct: np.ndarray | None = None) -> float:
    """The stance fraction (% of the cycle) of a mean moment curve over 0..100 %: the first
    crossing below STANCE_MOMENT_FRACTION of its peak after the peak, interpolated linearly."""
    m = np.asarray(moment_Nm_per_kg, dtype=float)
    pct = np.linspace(0.0, 100.0, m.size) if pct is None else np.asarray(pct, dtype=float)
    k = int(np.argmax(m))
    if m[k] <= 0.0:
        raise ValueError("the moment curve has no plantarflexor (positive) peak to end stance after")
    return _first_drop(m, pct, STANCE_MOMENT_FRACTION * m[k])


def stance_pct_from_force(grf_vertical_bw: np.ndarray, pct: np.ndarray | None = None) -> float:
    """The stance fraction (% of the cycle) of a mean vertical force over 0..100 %: its first
    crossing below STANCE_FORCE_BW after its peak, interpolated linearly."""
    f = np.asarray(grf_vertical_bw, dtype=float)
    pct = np.linspace(0.0, 100.0, f.size) if pct is None else np.asarray(pct, dtype=float)
    return _first_drop(f, pct, STANCE_FORCE_BW)


def _first_drop(curve: np.ndarray, pct: np.ndarray, threshold: float) -> float:
    k = int(np.argmax(curve))
    below = np.flatnonzero(curve[k:] < threshold)
    if not below.size:
        raise ValueError(f"the curve never falls below {threshold:g} after its peak: no swing")
    j = k + int(below[0])
    w = (curve[j - 1] - threshold) / (curve[j - 1] - curve[j])
    return float(pct[j - 1] + w * (pct[j] - pct[j - 1]))


def stride_time_from_stance(stance_pct: float) -> float:
    """Stride time (s) of a mode with this stance fraction, its swing lasting SWING_S."""
    if not 0.0 < stance_pct < 100.0:
        raise ValueError(f"stance_pct={stance_pct}: must lie strictly between 0 and 100")
    return SWING_S / (1.0 - stance_pct / 100.0)
