"""One sensing pipeline for simulation and prototype alike: 30 raw channels -> rearfoot and
forefoot force -> stance label, with a health check of the channels.

Channels 0..14 belong to the rearfoot module, 15..29 to the forefoot module (m1_x .. m5_z each).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sensing.config import ForceModelRecipe, StanceConfig
from sensing.force_model import NumpyMLP
from sensing.magnetometer import CHANNELS_PER_MODULE
from sensing.stance import Stance, StanceTracker

N_CHANNELS = 2 * CHANNELS_PER_MODULE


@dataclass
class SensingResult:
    force_rear_N: float
    force_fore_N: float
    stance: Stance
    faults: list[str]


class ChannelHealth:
    """Flags saturated channels (at the chip's full scale) and stuck ones (identical value for
    `stuck_samples` frames in a row, which a noisy live chip never gives)."""

    def __init__(self, full_scale_uT: float, stuck_samples: int = 50) -> None:
        self.full_scale_uT = full_scale_uT
        self.stuck_samples = stuck_samples
        self._last = np.full(N_CHANNELS, np.nan)
        self._repeats = np.zeros(N_CHANNELS, dtype=int)

    def check(self, channels_uT: np.ndarray) -> list[str]:
        faults = []
        saturated = np.flatnonzero(np.abs(channels_uT) >= self.full_scale_uT)
        if saturated.size:
            faults.append(f"saturated channels {saturated.tolist()}")
        same = channels_uT == self._last
        self._repeats = np.where(same, self._repeats + 1, 0)
        self._last = channels_uT.copy()
        stuck = np.flatnonzero(self._repeats >= self.stuck_samples)
        if stuck.size:
            faults.append(f"stuck channels {stuck.tolist()}")
        return faults


class SensingPipeline:
    """Per-module force models plus the stance classifier (see module docstring)."""

    def __init__(
        self,
        rear_model: NumpyMLP,
        fore_model: NumpyMLP,
        stance: StanceConfig,
        full_scale_uT: float = 50_000.0,
        baseline_uT: np.ndarray | None = None,
    ) -> None:
        self.models = (rear_model, fore_model)
        for m in self.models:
            if ForceModelRecipe(**m.metadata["recipe"]).baseline_subtraction and baseline_uT is None:
                raise ValueError(
                    "sensing pipeline: the force model subtracts a session baseline; "
                    "record the unloaded field first (baseline_uT)"
                )
        self.baseline_uT = np.zeros(N_CHANNELS) if baseline_uT is None else np.asarray(baseline_uT)
        self.tracker = StanceTracker(stance)
        self.health = ChannelHealth(full_scale_uT)

    @classmethod
    def load(cls, rear_dir: Path, fore_dir: Path, stance: StanceConfig, **kwargs) -> SensingPipeline:  # noqa: ANN003
        return cls(NumpyMLP.load(rear_dir), NumpyMLP.load(fore_dir), stance, **kwargs)

    def forces(self, channels_uT: np.ndarray) -> np.ndarray:
        """(..., 30) raw channels to (..., 2) forces [rear, fore], batch-friendly."""
        x = np.asarray(channels_uT, dtype=float)
        if x.shape[-1] != N_CHANNELS:
            raise ValueError(f"sensing pipeline: {x.shape[-1]} channels, expected {N_CHANNELS}")
        x = x - self.baseline_uT
        rear = self.models[0](x[..., :CHANNELS_PER_MODULE])
        fore = self.models[1](x[..., CHANNELS_PER_MODULE:])
        return np.stack([rear, fore], axis=-1)

    def process(self, channels_uT: np.ndarray) -> SensingResult:
        """One frame: forces, debounced stance, and any channel faults."""
        frame = np.asarray(channels_uT, dtype=float)
        faults = self.health.check(frame)
        rear, fore = self.forces(frame)
        stance = self.tracker.update(float(fore), float(rear))
        return SensingResult(float(rear), float(fore), stance, faults)
