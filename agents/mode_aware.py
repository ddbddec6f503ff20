"""The `mode-aware` baseline: what a commercial microprocessor hydraulic ankle does, from the
prototype's sensors only.

At every detected heel strike the stride just closed (`envs.sensed_events.StrideFeatures`) is
read as MODE_FEATURES: the stride period (speed), the stance fraction, the forefoot's share of
the load at the strike (stairs land on the forefoot), the angle change from strike to
foot-flat and when foot-flat came (slopes), the forefoot's share of the peak loads. The
nearest class centroid (each feature divided by its scale) names the mode of the stride to
come, and that class's schedule runs on the sensed phase, as `feedforward:sensed` does. A
stride is read one stride late (it must close first), as the commercial ankles adapt within a
step or two. No heel strike for `standing_after_s` while the foot is loaded is standing: the
damper holds `standing_damper_deg` until the next strike; a stride that long is not read.
Nothing the controller uses is unknown on the prototype: no gait clock, no true mode.
"""

from __future__ import annotations

import numpy as np

from agents.controllers import Controller, ControllerInput
from agents.project_config import ModeAwareConfig
from agents.rollout import reading_of
from envs.damper import Damper
from envs.env_config import PhaseEstimateConfig
from envs.schedule import schedule_servo_rows
from envs.sensed_events import FF, HS, EventDetector, StrideFeatures
from envs.simulator import AnkleBatch
from envs.walks import NOT_A_WALK, STRIDE_LABELS
from sensing.sensing_config import StanceConfig
from sensing.stance import foot_loaded

STANDING = "stand"  # the class name the controller reports while standing


def stride_feature_vector(s: StrideFeatures) -> np.ndarray:
    """MODE_FEATURES of one closed stride (NaN where an event was not seen)."""
    total = s.peak_rear_N + s.peak_fore_N
    return np.array([
        s.period_s,
        s.stance_s / s.period_s,
        s.fore_share_at_strike,
        s.theta_foot_flat_deg - s.theta_strike_deg,
        (s.events_s[FF] - s.events_s[HS]) / s.period_s,
        s.peak_fore_N / total if total > 0 else np.nan,
    ])


def nearest_class(features: np.ndarray, centroids: np.ndarray, scale: np.ndarray) -> int:
    """Index of the nearest centroid (rows) in scaled features; features not seen (NaN) are
    left out of the distance."""
    d = ((features[None, :] - centroids) / scale[None, :]) ** 2
    return int(np.argmin(np.nansum(d, axis=1)))


class ModeAwareController(Controller):
    """Mode from the sensed strides, then that mode's schedule (module doc)."""

    name = "mode-aware"

    def __init__(
        self, damper: Damper, cfg: ModeAwareConfig, stance: StanceConfig, phase: PhaseEstimateConfig
    ) -> None:
        if not cfg.classes:
            raise ValueError(
                "controller 'mode-aware': controllers.mode_aware has no classes; calibrate them with "
                "`ankle calibrate --per-mode` (configs/mode_aware.yaml ships one)"
            )
        self.cfg = cfg
        self.class_names = list(cfg.classes)
        self.centroids = np.array([c.centroid for c in cfg.classes.values()])
        self.scale = np.asarray(cfg.feature_scale, dtype=float)
        self.schedules = [
            (np.array([p.gait_pct for p in c.schedule.points], dtype=float),
             damper.servo_deg_for_damper([p.damper_deg for p in c.schedule.points]))
            for c in cfg.classes.values()
        ]
        self.standing_servo_deg = float(damper.servo_deg_for_damper(cfg.standing_damper_deg))
        self.contact_N = stance.contact_N
        self.detector = EventDetector(stance, phase)
        self.reset(1)

    @property
    def modes(self) -> list[str]:
        """Each ankle's present class (STANDING while standing)."""
        return [STANDING if s else self.class_names[c] for c, s in zip(self.mode_index, self.standing)]

    def reset(self, n_envs: int) -> None:
        self.detector.reset(n_envs)
        self.mode_index = np.full(n_envs, self.class_names.index(self.cfg.start), dtype=np.int64)
        self.standing = np.zeros(n_envs, dtype=bool)
        self._read = np.zeros(n_envs, dtype=np.int64)

    def act(self, reading: ControllerInput) -> np.ndarray:
        phase = self.detector.update(
            reading.time_s, reading.force_rear_N, reading.force_fore_N, reading.theta_deg
        )
        last = self.detector.estimator.last_strike_s
        for i, strides in enumerate(self.detector.strides):
            if len(strides) > self._read[i]:
                self._read[i] = len(strides)
                closed = strides[-1]
                if closed.period_s < self.cfg.standing_after_s:
                    features = stride_feature_vector(closed)
                    self.mode_index[i] = nearest_class(features, self.centroids, self.scale)
            rear, fore = float(reading.force_rear_N[i]), float(reading.force_fore_N[i])
            loaded = foot_loaded(rear, fore, self.contact_N)
            quiet = not reading.time_s[i] - last[i] < self.cfg.standing_after_s  # NaN: no strike yet
            self.standing[i] = loaded and quiet and np.isfinite(last[i])
        out = np.empty(phase.shape)
        for k, (pct, servo) in enumerate(self.schedules):
            mine = self.mode_index == k
            if mine.any():
                out[mine] = schedule_servo_rows(pct, servo, np.ascontiguousarray(phase[mine]))
        out[self.standing] = self.standing_servo_deg
        return out


READ_AT_PCT = 30.0  # a walking stride's estimated mode: the class in effect at this gait %


def mode_confusion(
    batch: AnkleBatch, controller: ModeAwareController, n_strides: int
) -> dict[str, dict[str, int]]:
    """{true stride label: {estimated class: strides}} of a reset walk batch under the
    controller: a walking stride counts the class in effect at READ_AT_PCT of it, a standing
    one STANDING if the controller said standing at any step of it."""
    n = batch.n_envs
    controller.reset(n)
    seen_pct = np.zeros(n, dtype=bool)
    stood = np.zeros(n, dtype=bool)
    estimate: list[str | None] = [None] * n
    out: dict[str, dict[str, int]] = {}
    while (batch.stride_count < n_strides).any():
        reading = reading_of(batch)
        command = controller.act(reading)
        modes = controller.modes
        for i in range(n):
            stood[i] |= controller.standing[i]
            if not seen_pct[i] and reading.gait_pct[i] >= READ_AT_PCT:
                seen_pct[i], estimate[i] = True, modes[i]
        labels, counts = batch.stride_label.copy(), batch.stride_count.copy()
        for i in np.flatnonzero(batch.step(command)):
            if counts[i] < n_strides and labels[i] != NOT_A_WALK:
                truth = STRIDE_LABELS[labels[i]]
                said = STANDING if truth == STANDING and stood[i] else estimate[i] or "none"
                row = out.setdefault(truth, {})
                row[said] = row.get(said, 0) + 1
            seen_pct[i], stood[i], estimate[i] = False, False, None
    return out
