"""The paper's rule-based stance classifier on (forefoot, rearfoot) force (II-E, III-B).

Below `contact_N` of total force: no-contact. Otherwise the forefoot share of the total decides:
heel-strike (rearfoot only), foot-flat (bilateral, rearfoot-dominant), dorsiflexion (bilateral,
forefoot-dominant), toe-off (forefoot only). `StanceTracker` adds optional debouncing for
streams: a new label must persist for `debounce_samples` samples before it is reported.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np

from sensing.config import StanceConfig


class Stance(IntEnum):
    NO_CONTACT = 0
    HEEL_STRIKE = 1
    FOOT_FLAT = 2
    DORSIFLEXION = 3
    TOE_OFF = 4

    @property
    def label(self) -> str:
        return self.name.lower().replace("_", "-")


def classify(fore_N: np.ndarray | float, rear_N: np.ndarray | float, cfg: StanceConfig) -> np.ndarray:
    """Stance codes (Stance values) for forces in N; arrays broadcast."""
    fore = np.maximum(np.asarray(fore_N, dtype=float), 0.0)
    rear = np.maximum(np.asarray(rear_N, dtype=float), 0.0)
    total = fore + rear
    share = np.divide(fore, total, out=np.zeros_like(total), where=total > 0)
    edges = [cfg.heel_strike_max_fore_share, cfg.foot_flat_max_fore_share, cfg.dorsiflexion_max_fore_share]
    code = 1 + np.searchsorted(edges, share, side="right")
    return np.where(total < cfg.contact_N, Stance.NO_CONTACT, code).astype(np.int64)


class StanceTracker:
    """Streaming classifier with debouncing (one noisy sample does not flip the state)."""

    def __init__(self, cfg: StanceConfig) -> None:
        self.cfg = cfg
        self.reset()

    def reset(self) -> None:
        self.state = Stance.NO_CONTACT
        self._candidate = Stance.NO_CONTACT
        self._count = 0

    def update(self, fore_N: float, rear_N: float) -> Stance:
        raw = Stance(int(classify(fore_N, rear_N, self.cfg)))
        if raw == self.state:
            self._count = 0
            return self.state
        if raw != self._candidate:
            self._candidate, self._count = raw, 0
        self._count += 1
        if self._count >= self.cfg.debounce_samples:
            self.state, self._count = raw, 0
        return self.state
