"""The unloaded reference field: a tare at rest, then re-zeroing in swing.

A magnetometer's offsets move with temperature, the magnets' settling and the lattice's creep,
so the force models read the field relative to an unloaded reference (`ForceModelRecipe.tare`)
and every session has one:

- in data, the median field of the samples labelled unloaded, spread across the session
  (`session_references`);
- at start-up, the mean field over a short rest (`ReferenceField.tare`), refused when a channel
  moves (the foot is not at rest) or when the models read the rest as a load;
- while walking, re-zeroing in swing (`ReferenceField.update`): once the foot has been in
  swing for `TareConfig.settle_s`, the reference follows the field through the first-order
  low-pass ref += a (x - ref), a = dt / (tau + dt) (time constant tau_s), so drift and
  temperature are cancelled stride by stride. In stance the reference holds. Swing is the
  stance classifier's no-contact, or (opt-in, `TareConfig.swing_band_N`) the total force near
  its own minimum over the last stride while that stride spans a walking range
  (`RelativeSwing`): an offset that lifts the swing reading above the contact threshold would
  otherwise stop re-zeroing for good.

`SensingPipeline` owns one `ReferenceField`; the magnetometer environment and the deployer
run through that pipeline, so the three share this code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from sensing.sensing_config import TareConfig


@njit(cache=True)
def _follow(reference_uT: np.ndarray, frame_uT: np.ndarray, alpha: float) -> None:
    """One step of the re-zero low-pass, in place: ref += alpha (x - ref)."""
    for k in range(reference_uT.size):
        reference_uT[k] += alpha * (frame_uT[k] - reference_uT[k])


@njit(cache=True)
def _window_range(totals_N: np.ndarray) -> tuple[float, float]:
    """Minimum and maximum of the window (NaN if any entry is: a window with a lost frame
    decides nothing)."""
    lo, hi = totals_N[0], totals_N[0]
    for v in totals_N:
        if not math.isfinite(v):
            return math.nan, math.nan
        lo, hi = min(lo, v), max(hi, v)
    return lo, hi


class RelativeSwing:
    """Swing read against the walk's own forces: the total within `swing_band_N` of its
    minimum over the last `swing_window_s`, while that window spans `walking_range_N` (see
    module doc). False until the window has filled, and always with `swing_band_N` 0."""

    def __init__(self, cfg: TareConfig, dt_s: float) -> None:
        self.cfg = cfg
        self.totals_N = np.full(max(2, int(round(cfg.swing_window_s / dt_s))), np.nan)
        self.frames = 0

    def reset(self) -> None:
        """Forget the window (after a tare the forces read against another reference)."""
        self.totals_N[:] = np.nan
        self.frames = 0

    def update(self, total_N: float) -> bool:
        if self.cfg.swing_band_N <= 0.0:  # off: no window to keep on the frame's hot path
            return False
        self.totals_N[self.frames % self.totals_N.size] = total_N
        self.frames += 1
        if self.frames < self.totals_N.size:
            return False
        lo, hi = _window_range(self.totals_N)
        return hi - lo >= self.cfg.walking_range_N and total_N <= lo + self.cfg.swing_band_N


class TareError(ValueError):
    """A tare could not be taken: the message says why, in one line for the user."""


def session_references(
    channels_uT: np.ndarray, labels: np.ndarray, session: np.ndarray, unloaded_max: float
) -> np.ndarray:
    """(T, C) reference field of each sample: its session's median over samples labelled
    unloaded (label <= unloaded_max). A session without one is an error naming it."""
    ref = np.empty_like(channels_uT, dtype=float)
    for s in np.unique(session):
        sel = session == s
        rest = sel & (labels <= unloaded_max)
        if not rest.any():
            raise TareError(
                f"session {int(s)}: no sample labelled unloaded (force <= {unloaded_max:g}); "
                "a tared recipe needs some in every session"
            )
        ref[sel] = np.median(channels_uT[rest], axis=0)
    return ref


@dataclass
class TareReport:
    """What a tare found: the reference, the channels' spread over the rest and its length."""

    reference_uT: np.ndarray
    max_sd_uT: float
    frames: int


class ReferenceField:
    """The reference the pipeline subtracts, with the tare and the re-zero filter (module doc)."""

    def __init__(self, cfg: TareConfig, dt_s: float, reference_uT: np.ndarray | None = None) -> None:
        self.cfg = cfg
        self.dt_s = dt_s
        self.alpha = dt_s / (cfg.tau_s + dt_s)
        self.settle_frames = int(np.ceil(cfg.settle_s / dt_s))
        self.reference_uT = None if reference_uT is None else np.array(reference_uT, dtype=float)
        self.unloaded_frames = 0
        self.rezero_frames = 0  # frames the reference followed the field (for the log)

    def tare(self, frames_uT: np.ndarray) -> TareReport:
        """Set the reference from frames (T, C) taken at rest; refuses a moving foot."""
        frames = np.asarray(frames_uT, dtype=float)
        if frames.ndim != 2 or frames.shape[0] < 2:
            raise TareError(f"tare: {frames.shape[0] if frames.ndim == 2 else 0} frames, needs at least 2")
        sd = frames.std(axis=0)
        worst = int(np.argmax(sd))
        if sd[worst] > self.cfg.max_rest_sd_uT:
            raise TareError(
                f"tare: the foot is not at rest (channel {worst} moved with SD {sd[worst]:.0f} uT "
                f"over {frames.shape[0]} frames, allowed {self.cfg.max_rest_sd_uT:g}); "
                "keep the foot unloaded and still during the tare"
            )
        self.reference_uT = frames.mean(axis=0)
        self.unloaded_frames = 0
        return TareReport(self.reference_uT.copy(), float(sd[worst]), int(frames.shape[0]))

    def update(self, frame_uT: np.ndarray, unloaded: bool) -> bool:
        """One frame with the classifier's verdict; True if the reference followed the field."""
        self.unloaded_frames = self.unloaded_frames + 1 if unloaded else 0
        if not self.cfg.rezero or self.reference_uT is None or self.unloaded_frames <= self.settle_frames:
            return False
        _follow(self.reference_uT, frame_uT, self.alpha)
        self.rezero_frames += 1
        return True
