"""One sensing pipeline for simulation and prototype alike: 30 raw channels -> rearfoot and
forefoot force -> stance label, with the unloaded reference (tare, re-zeroing in swing) and a
health check of the channels.

Channels 0..14 belong to the rearfoot module, 15..29 to the forefoot module (m1_x .. m5_z each).
The models read x - reference + unloaded, where `unloaded` is the unloaded field in the model's
input space (zero for a tared model, the training rest field for an untared one), so a live
reference re-zeroes both kinds. Before any tare, an untared model's reference is its training
rest field (it reads the raw field); a tared model needs a tare first.

Models with a history window of k frames read the frames t, t-1, ..., t-k: the pipeline keeps
that window itself (filled with the first frame after a start or a tare, as in training); the
batch path `forces` reads its frames (T, 30) as a stream.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numba import njit

from sensing.datasets import previous_frames
from sensing.force_model import NumpyMLP, window_inputs
from sensing.magnetometer import CHANNELS_PER_MODULE
from sensing.sensing_config import StanceConfig, TareConfig
from sensing.stance import Stance, StanceTracker
from sensing.tare import ReferenceField, RelativeSwing, TareError, TareReport

N_CHANNELS = 2 * CHANNELS_PER_MODULE


@dataclass
class SensingResult:
    """One frame's output: forces (N) in the project's (rear, fore) order, label, faults."""

    force_rear_N: float
    force_fore_N: float
    stance: Stance
    faults: list[str]
    rezeroed: bool = False


@njit(cache=True)
def _count_faults(
    frame: np.ndarray, last: np.ndarray, repeats: np.ndarray, full_scale_uT: float, stuck_samples: int
) -> int:
    """Update the repeat counters in place; the number of saturated or stuck channels."""
    bad = 0
    for k in range(frame.size):
        repeats[k] = repeats[k] + 1 if frame[k] == last[k] else 0
        last[k] = frame[k]
        if abs(frame[k]) >= full_scale_uT or repeats[k] >= stuck_samples:
            bad += 1
    return bad


class ChannelHealth:
    """Flags saturated channels (at the chip's full scale) and stuck ones (identical value for
    `stuck_samples` frames in a row, which a noisy live chip never gives)."""

    def __init__(self, full_scale_uT: float, stuck_samples: int = 50) -> None:
        self.full_scale_uT = full_scale_uT
        self.stuck_samples = stuck_samples
        self._last = np.full(N_CHANNELS, np.nan)
        self._repeats = np.zeros(N_CHANNELS, dtype=np.int64)

    def check(self, channels_uT: np.ndarray) -> list[str]:
        if not _count_faults(channels_uT, self._last, self._repeats, self.full_scale_uT, self.stuck_samples):
            return []
        faults = []
        saturated = np.flatnonzero(np.abs(channels_uT) >= self.full_scale_uT)
        if saturated.size:
            faults.append(f"saturated channels {saturated.tolist()}")
        stuck = np.flatnonzero(self._repeats >= self.stuck_samples)
        if stuck.size:
            faults.append(f"stuck channels {stuck.tolist()}")
        return faults


@njit(cache=True)
def _dense_frame(
    x: np.ndarray,
    shift: np.ndarray,
    weights: tuple[np.ndarray, ...],
    biases: tuple[np.ndarray, ...],
    spans: tuple[np.ndarray, ...],
) -> np.ndarray:
    """One frame through dense ReLU layers (linear last), inputs x - shift: compiled, since a
    single frame's cost in numpy is call overhead, not arithmetic. Row i of layer k has its
    nonzero weights in columns spans[k][i, 0] .. spans[k][i, 1] - 1 (its module's block)."""
    h = x - shift
    last = len(weights) - 1
    for k in range(len(weights)):
        w, out, span = weights[k], biases[k].copy(), spans[k]
        for i in range(w.shape[0]):
            hi = h[i]
            if hi != 0.0:
                for j in range(span[i, 0], span[i, 1]):
                    out[j] += hi * w[i, j]
        if k < last:
            np.maximum(out, 0.0, out)
        h = out
    return h


@njit(cache=True)
def _push(window: np.ndarray, frame: np.ndarray, filled: bool) -> None:
    """The frame into the window (k + 1, C), nearest first, in place; an empty window is filled
    with it (the repeat of the first frame a dataset's stream starts with)."""
    if filled:
        for j in range(window.shape[0] - 1, 0, -1):
            window[j, :] = window[j - 1, :]
    else:
        for j in range(1, window.shape[0]):
            window[j, :] = frame
    window[0, :] = frame


@njit(cache=True)
def _temperature_corrected(
    frame: np.ndarray, ref: np.ndarray, t_degC: np.ndarray, coeff: float, t_ref_degC: float
) -> np.ndarray:
    """ref + (frame - ref) / (1 + coeff (T - T_ref)), T per chip of 3 channels or one for all."""
    out = np.empty_like(frame)
    per_chip = t_degC.size > 1
    for k in range(frame.size):
        t = t_degC[k // 3] if per_chip else t_degC[0]
        out[k] = ref[k] + (frame[k] - ref[k]) / (1.0 + coeff * (t - t_ref_degC))
    return out


def _column_spans(w: np.ndarray) -> np.ndarray:
    """(rows, 2) first and one-past-last nonzero column of each row (0, 0 for a zero row): a
    block-diagonal layer's frame pass skips the other module's block."""
    nonzero = w != 0.0
    any_ = nonzero.any(axis=1)
    lo = np.where(any_, nonzero.argmax(axis=1), 0)
    hi = np.where(any_, w.shape[1] - nonzero[:, ::-1].argmax(axis=1), 0)
    return np.column_stack([lo, hi]).astype(np.int64)


class FusedModels:
    """The two modules' networks as one block-diagonal network with the standardisation folded
    into the first layer: one pass per frame instead of two (compiled for single frames, numpy
    for batches). Equal to the two models to rounding; both need the same number of layers and
    the same history k. Its inputs are the window of both modules' frames, (k + 1) x 30 nearest
    frame first: the first layer's rows are each model's, reordered to that layout."""

    def __init__(self, rear: NumpyMLP, fore: NumpyMLP) -> None:
        n, frames = CHANNELS_PER_MODULE, rear.history + 1
        # fused input j * 30 + m * 15 + c is model m's input j * 15 + c
        order = np.arange(frames * 2 * n).reshape(frames, 2, n)
        rows = np.empty(order.size, dtype=np.int64)
        rows[order[:, 0, :].ravel()] = np.arange(frames * n)
        rows[order[:, 1, :].ravel()] = frames * n + np.arange(frames * n)
        self.mean = np.concatenate([rear.mean, fore.mean])[rows]
        scale = np.concatenate([rear.scale, fore.scale])[rows]
        self.weights, self.biases = [], []
        for k, (wr, wf) in enumerate(zip(rear.weights, fore.weights)):
            w = np.zeros((wr.shape[0] + wf.shape[0], wr.shape[1] + wf.shape[1]))
            w[: wr.shape[0], : wr.shape[1]] = wr
            w[wr.shape[0] :, wr.shape[1] :] = wf
            if k == 0:
                w = w[rows] / scale[:, None]
            self.weights.append(w)
            self.biases.append(np.concatenate([rear.biases[k], fore.biases[k]]))
        self.weights_t, self.biases_t = tuple(self.weights), tuple(self.biases)
        self.spans_t = tuple(_column_spans(w) for w in self.weights)

    def frame(self, x: np.ndarray, shift: np.ndarray) -> np.ndarray:
        """One window ((k + 1) 30,): forces (2,) for model inputs x - shift + mean (shift
        includes mean)."""
        return _dense_frame(x, shift, self.weights_t, self.biases_t, self.spans_t)

    def __call__(self, inputs: np.ndarray) -> np.ndarray:
        """(..., (k + 1) 30) windows of model inputs (before standardisation) to (..., 2)
        forces [rear, fore]."""
        h = inputs - self.mean
        last = len(self.weights) - 1
        for k, (w, b) in enumerate(zip(self.weights, self.biases)):
            h = h @ w
            h += b
            if k < last:
                np.maximum(h, 0.0, out=h)
        return h


class SensingPipeline:
    """Per-module force models, the unloaded reference and the stance classifier (module doc)."""

    def __init__(
        self,
        rear_model: NumpyMLP,
        fore_model: NumpyMLP,
        stance: StanceConfig,
        tare: TareConfig | None = None,
        rate_hz: float = 100.0,
        full_scale_uT: float = 50_000.0,
        reference_uT: np.ndarray | None = None,
    ) -> None:
        self.models = (rear_model, fore_model)
        if rear_model.history != fore_model.history:
            raise ValueError(
                f"sensing pipeline: the rear model reads {rear_model.history} previous frames, the "
                f"fore model {fore_model.history}; train both with the same history"
            )
        self.history = rear_model.history
        self._window = np.zeros((self.history + 1, N_CHANNELS))
        self._window_filled = False
        self.stance_cfg, self.tare_cfg, self.rate_hz = stance, tare, rate_hz
        self.tared = any(m.tared for m in self.models)
        rests = [m.rest_field_uT for m in self.models]
        self.rest_field_uT = None if any(r is None for r in rests) else np.concatenate(rests)
        self.unloaded_uT = (
            None if self.rest_field_uT is None else np.concatenate([m.unloaded_uT for m in self.models])  # type: ignore[misc]
        )
        tare = tare or TareConfig()
        if self.unloaded_uT is None:  # format-1 models: raw field, no tare and no re-zeroing
            if self.tared:
                raise ValueError("sensing pipeline: a tared force model without a rest field (format 1)")
            self.unloaded_uT = np.zeros(N_CHANNELS)
            reference_uT, tare = self.unloaded_uT, tare.model_copy(update={"rezero": False})
        elif reference_uT is None and not self.tared:
            reference_uT = self.unloaded_uT  # untared: the raw field until a tare or a re-zero
        self.reference = ReferenceField(tare, 1.0 / rate_hz, reference_uT)
        self.swing = RelativeSwing(tare, 1.0 / rate_hz)
        self.tracker = StanceTracker(stance)
        self.health = ChannelHealth(full_scale_uT)
        same_depth = len(rear_model.weights) == len(fore_model.weights)
        self._fused = FusedModels(rear_model, fore_model) if same_depth else None
        self._shift: np.ndarray | None = None

    @classmethod
    def load(
        cls,
        rear_dir: Path,
        fore_dir: Path,
        stance: StanceConfig,
        tare: TareConfig | None = None,
        rate_hz: float = 100.0,
        full_scale_uT: float = 50_000.0,
    ) -> SensingPipeline:
        return cls(NumpyMLP.load(rear_dir), NumpyMLP.load(fore_dir), stance, tare, rate_hz, full_scale_uT)

    def fresh(self) -> SensingPipeline:
        """A pipeline with the same models and settings and no state (a new session)."""
        rear, fore = self.models
        return SensingPipeline(
            rear, fore, self.stance_cfg, self.tare_cfg, self.rate_hz, self.health.full_scale_uT
        )

    @property
    def needs_tare(self) -> bool:
        """True while a tared model has no reference yet."""
        return self.reference.reference_uT is None

    def tare(self, frames_uT: np.ndarray, check_unloaded: bool = True) -> TareReport:
        """Take the reference from frames (T, 30) of the foot at rest. Refused (TareError) when
        a channel moves, or (with `check_unloaded`) when the rest reads as loaded against the
        training rest field: the guard for a user's start-up, where nobody knows the foot is off
        the ground. A simulated session's rest is unloaded by construction, and its per-session
        offsets may legitimately read as a load against the training field."""
        frames = np.asarray(frames_uT, dtype=float)
        if frames.ndim != 2 or frames.shape[1] != N_CHANNELS:
            raise TareError(f"tare: frames of shape {frames.shape}, expected (T, {N_CHANNELS})")
        if self.rest_field_uT is None:
            raise TareError("tare: the force models have no rest field (format 1); retrain them to tare")
        rest = (frames.mean(axis=0) - self.rest_field_uT + self.unloaded_uT)[None, :]
        rear, fore = self._models(rest, np.repeat(rest[:, None, :], self.history, axis=1))[0]
        limit = self.reference.cfg.max_rest_force_N
        if check_unloaded and max(rear, fore) > limit:
            raise TareError(
                f"tare: the foot is not unloaded (the rest reads rear {rear:.0f} N, fore {fore:.0f} N "
                f"against the training rest field, allowed {limit:g} N); lift the foot during the tare"
            )
        self.tracker.reset()
        self.swing.reset()
        self._shift = None
        self._window_filled = False
        return self.reference.tare(frames)

    def _models(self, inputs: np.ndarray, previous: np.ndarray) -> np.ndarray:
        """Model inputs (T, 30) and the frames before each (T, history, 30) to (T, 2) forces
        [rear, fore]."""
        if self._fused is not None:
            return self._fused(window_inputs(inputs, previous, self.history))
        n, out = CHANNELS_PER_MODULE, []
        for k, model in enumerate(self.models):
            c = slice(k * n, (k + 1) * n)
            out.append(model(window_inputs(inputs[:, c], previous[:, :, c], self.history)))
        return np.stack(out, axis=-1)

    def forces(self, channels_uT: np.ndarray) -> np.ndarray:
        """(T, 30) raw channels, or one frame (30,), to (T, 2) or (2,) forces [rear, fore]
        against the present reference, batch-friendly (the reference does not move here;
        `process` re-zeroes). With a history window the T frames are read as one stream
        (its first frame repeating before it); one frame is read as a still foot."""
        x = np.asarray(channels_uT, dtype=float)
        if x.shape[-1] != N_CHANNELS or x.ndim > 2:
            raise ValueError(f"sensing pipeline: frames of shape {x.shape}, expected (T, {N_CHANNELS})")
        ref = self.reference.reference_uT
        if ref is None:
            raise TareError("sensing pipeline: the force models are tared; take a tare first")
        inputs = np.atleast_2d(x - (ref - self.unloaded_uT))
        out = self._models(inputs, previous_frames(inputs, self.history))
        return out[0] if x.ndim == 1 else out

    def _frame_forces(self, frame: np.ndarray) -> tuple[float, float]:
        """One frame's forces; the frame joins the history window first."""
        if frame.shape != (N_CHANNELS,):
            raise ValueError(f"sensing pipeline: a frame of shape {frame.shape}, expected ({N_CHANNELS},)")
        ref = self.reference.reference_uT
        if ref is None:
            raise TareError("sensing pipeline: the force models are tared; take a tare first")
        _push(self._window, frame, self._window_filled)
        self._window_filled = True
        if self._fused is None:
            shifted = self._window - (ref - self.unloaded_uT)
            rear, fore = self._models(shifted[:1], shifted[None, 1:])[0]
            return float(rear), float(fore)
        if self._shift is None:  # ref - unloaded + mean, per frame of the window, until the reference moves
            self._shift = np.tile(ref - self.unloaded_uT, self.history + 1) + self._fused.mean
        out = self._fused.frame(self._window.ravel(), self._shift)
        return float(out[0]), float(out[1])

    def temperature_corrected(self, frame: np.ndarray, temperature_degC: np.ndarray | float) -> np.ndarray:
        """The frame with its change from the reference divided by the remanence's temperature
        factor 1 + coeff (T - T_ref); T per chip (10 values, 3 channels each) or one value."""
        cfg, ref = self.reference.cfg, self.reference.reference_uT
        if ref is None or cfg.temperature_coeff_per_degC == 0.0:
            return frame
        t = np.atleast_1d(np.asarray(temperature_degC, dtype=float))
        if t.size not in (1, N_CHANNELS // 3):
            raise ValueError(f"sensing pipeline: {t.size} temperatures, expected 1 or {N_CHANNELS // 3}")
        return _temperature_corrected(frame, ref, t, cfg.temperature_coeff_per_degC, cfg.temperature_ref_degC)

    def process(
        self, channels_uT: np.ndarray, temperature_degC: np.ndarray | float | None = None
    ) -> SensingResult:
        """One frame: forces, debounced stance, re-zeroing in swing, and any channel faults;
        with the chips' temperature, the field change is temperature-corrected first."""
        frame = np.asarray(channels_uT, dtype=float)
        faults = self.health.check(frame)
        inputs = frame if temperature_degC is None else self.temperature_corrected(frame, temperature_degC)
        rear, fore = self._frame_forces(inputs)
        stance = self.tracker.update(rear, fore)
        in_swing = self.swing.update(rear + fore) or stance == Stance.NO_CONTACT
        rezeroed = self.reference.update(frame, in_swing)
        if rezeroed:
            self._shift = None
        return SensingResult(rear, fore, stance, faults, rezeroed)

    def stream(
        self, frames_uT: np.ndarray, temperature_degC: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """`process` over frames (T, 30) in order (temperatures (T,) or (T, 10) if known):
        forces (T, 2) [rear, fore] and stance codes."""
        frames = np.asarray(frames_uT, dtype=float)
        forces = np.empty((frames.shape[0], 2))
        codes = np.empty(frames.shape[0], dtype=np.int64)
        for k, frame in enumerate(frames):
            r = self.process(frame, None if temperature_degC is None else temperature_degC[k])
            forces[k] = r.force_rear_N, r.force_fore_N
            codes[k] = r.stance
        return forces, codes
