"""The unloaded reference field: a tare at rest, then re-zeroing in swing.

A magnetometer's offsets move with temperature, the magnets' settling and the lattice's creep,
so the force models read the field relative to an unloaded reference (`ForceModelRecipe.tare`)
and every session has one:

- in data, the median field of the samples labelled unloaded, spread across the session
  (`session_references`);
- at start-up, the mean field over a short rest (`ReferenceField.tare`), refused when a channel
  moves (the foot is not at rest) or when the models read the rest as a load;
- while walking, re-zeroing in swing (`ReferenceField.update`): once the stance classifier has
  said no-contact for `TareConfig.settle_s`, the reference follows the field through the
  first-order low-pass ref += a (x - ref), a = dt / (tau + dt) (time constant tau_s), so drift
  and temperature are cancelled stride by stride. In stance the reference holds.

`SensingPipeline` owns one `ReferenceField`; the magnetometer environment and the deployer
run through that pipeline, so the three share this code.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from sensing.config import TareConfig


@njit(cache=True)
def _follow(reference_uT: np.ndarray, frame_uT: np.ndarray, alpha: float) -> None:
    """One step of the re-zero low-pass, in place: ref += alpha (x - ref)."""
    for k in range(reference_uT.size):
        reference_uT[k] += alpha * (frame_uT[k] - reference_uT[k])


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
