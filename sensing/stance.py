"""The paper's rule-based stance classifier on (rearfoot, forefoot) force (II-E, III-B), and
the project's one "foot loaded" detector.

Every force pair in the project is ordered (rear, fore). The foot is loaded when the total
force reaches `StanceConfig.contact_N` (`foot_loaded`, also called by the sensed gait phase and
the observation's heel-strike clock). Unloaded: no-contact. Otherwise the forefoot share of the
total decides: heel-strike (rearfoot only), foot-flat (bilateral, rearfoot-dominant),
dorsiflexion (bilateral, forefoot-dominant), toe-off (forefoot only). `StanceTracker` adds
optional debouncing for streams: a new label must persist for `debounce_samples` samples.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np
from numba import njit

from sensing.sensing_config import StanceConfig


class Stance(IntEnum):
    """The classifier's labels, in gait order; the value is the code the controllers index."""

    NO_CONTACT = 0
    HEEL_STRIKE = 1
    FOOT_FLAT = 2
    DORSIFLEXION = 3
    TOE_OFF = 4

    @property
    def label(self) -> str:
        return self.name.lower().replace("_", "-")


@njit(cache=True)
def foot_loaded(rear_N: float, fore_N: float, contact_N: float) -> bool:
    """The one "foot loaded" test: total plantar force (as estimated, so noise may make one
    module negative) at or above `contact_N`. Numba-callable, so the environment's heel-strike
    clock and sensed phase use the same test as the classifier; scalars and arrays alike."""
    return rear_N + fore_N >= contact_N


@njit(cache=True)
def stance_code(
    rear_N: float,
    fore_N: float,
    contact_N: float,
    heel_strike_max: float,
    foot_flat_max: float,
    dorsiflexion_max: float,
) -> int:
    """The classifier's rule for one force pair (numba-callable): a Stance value."""
    if not foot_loaded(rear_N, fore_N, contact_N):
        return 0
    rear, fore = max(rear_N, 0.0), max(fore_N, 0.0)
    share = fore / (rear + fore)
    if share < heel_strike_max:  # each threshold belongs to the label above it
        return 1
    if share < foot_flat_max:
        return 2
    if share < dorsiflexion_max:
        return 3
    return 4


@njit(cache=True)
def _classify_flat(rear_N: np.ndarray, fore_N: np.ndarray, edges: np.ndarray) -> np.ndarray:
    out = np.empty(rear_N.size, dtype=np.int64)
    for k in range(rear_N.size):
        out[k] = stance_code(rear_N[k], fore_N[k], edges[0], edges[1], edges[2], edges[3])
    return out


def _edges(cfg: StanceConfig) -> np.ndarray:
    return np.array(
        [
            cfg.contact_N,
            cfg.heel_strike_max_fore_share,
            cfg.foot_flat_max_fore_share,
            cfg.dorsiflexion_max_fore_share,
        ]
    )


def classify(rear_N: np.ndarray | float, fore_N: np.ndarray | float, cfg: StanceConfig) -> np.ndarray:
    """Stance codes (Stance values) for forces in N; arrays broadcast. Negative estimates
    (noise around zero) count as zero in the forefoot share."""
    rear, fore = np.broadcast_arrays(np.asarray(rear_N, dtype=float), np.asarray(fore_N, dtype=float))
    codes = _classify_flat(
        np.ascontiguousarray(rear).ravel(), np.ascontiguousarray(fore).ravel(), _edges(cfg)
    )
    return codes.reshape(rear.shape)


class StanceTracker:
    """Streaming classifier with debouncing (one noisy sample does not flip the state)."""

    def __init__(self, cfg: StanceConfig) -> None:
        self.cfg = cfg
        self._edges = tuple(float(v) for v in _edges(cfg))
        self.reset()

    def reset(self) -> None:
        self.state = Stance.NO_CONTACT
        self._candidate = Stance.NO_CONTACT
        self._count = 0

    def update(self, rear_N: float, fore_N: float) -> Stance:
        raw = Stance(stance_code(rear_N, fore_N, *self._edges))
        if raw == self.state:
            self._count = 0
            return self.state
        if raw != self._candidate:
            self._candidate, self._count = raw, 0
        self._count += 1
        if self._count >= self.cfg.debounce_samples:
            self.state, self._count = raw, 0
        return self.state
