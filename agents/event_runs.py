"""The gait-event and phase benchmark: run simulated ankles, detect their gait events from the
sensed forces as the prototype would (`envs.sensed_events.EventDetector`) and score them against
the simulator's truth, per stride label (a gait mode, or a walk's transition) and for the
strides either side of each change of label (docs/gait-events.md).

Scores per group: heel-strike, foot-flat, heel-off and toe-off timing error (median and 95th
percentile of |error|, median signed error, in ms; missed events counted), the phase
estimate's error (% of the cycle, on the circle), stance-label agreement (the classifier on
the sensed forces against the same classifier on the true ones) and false heel strikes (a
detected strike no true one matches), counted apart while standing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agents.rollout import reading_of
from envs.env_config import PhaseEstimateConfig
from envs.sensed_events import (
    EVENTS,
    HS,
    EventDetector,
    match_strides,
    phase_error_pct,
    timing_summary,
    true_events,
)
from envs.simulator import AnkleBatch
from envs.walks import NOT_A_WALK, STRIDE_LABELS
from sensing.sensing_config import StanceConfig
from sensing.stance import classify

STANDING = "stand"  # the stride label of a standing segment
AROUND = "around transitions"  # the group of strides either side of a change of label
AFTER_STANDING = "after standing"  # the group of the first stride after each standing segment
STRIDES_AROUND = 2  # strides either side of each change that join that group


@dataclass
class EventRecord:
    """One ankle's run at the control rate (time, stride, true gait %, true and sensed module
    forces, phase estimate, classifier code on the sensed forces), its strides' stance % and
    the detected events (strides, 4)."""

    time_s: np.ndarray
    stride: np.ndarray
    gait_pct: np.ndarray
    true_N: np.ndarray  # (steps, 2) rear, fore
    sensed_N: np.ndarray
    phase_pct: np.ndarray
    code: np.ndarray
    stance_pct: np.ndarray
    detected_s: np.ndarray
    walk_label: np.ndarray  # per stride: its index in envs.walks.STRIDE_LABELS (NOT_A_WALK outside walks)

    def labels(self, otherwise: str) -> list[str]:
        """Each stride's label's name; `otherwise` for strides outside a walk."""
        return [otherwise if k == NOT_A_WALK else STRIDE_LABELS[k] for k in self.walk_label]


def record_events(
    batch: AnkleBatch, n_strides: int, stance: StanceConfig, phase: PhaseEstimateConfig, command_deg: float
) -> list[EventRecord]:
    """Every ankle of a reset batch for n_strides strides under a constant servo command (the
    plantar forces do not depend on the damper), its events detected step by step."""
    n = batch.n_envs
    detector = EventDetector(stance, phase)
    detector.reset(n)
    command = np.full(n, command_deg)
    columns: list[np.ndarray] = []
    stance_pct: list[list[float]] = [[float(batch.current_stance_pct[i])] for i in range(n)]
    while (batch.stride_count < n_strides).any():
        r = reading_of(batch)
        true = (batch.current(batch.force_rear_N), batch.current(batch.force_fore_N))
        pct = detector.update(r.time_s, r.force_rear_N, r.force_fore_N, r.theta_deg)
        columns.append(np.column_stack([
            r.time_s, batch.stride_count, r.gait_pct, *true, r.force_rear_N, r.force_fore_N, pct,
            detector.codes, batch.stride_label,
        ]))
        for i in np.flatnonzero(batch.step(command)):
            stance_pct[i].append(float(batch.current_stance_pct[i]))
    table = np.stack(columns, axis=1)
    records = []
    for i in range(n):
        t = table[i][table[i][:, 1] < n_strides]
        detected = detector.detected_events(i)
        detected = detected[detected[:, HS] <= t[-1, 0]]  # strides begun after the run's last kept step go
        records.append(EventRecord(
            time_s=t[:, 0], stride=t[:, 1].astype(np.int64), gait_pct=t[:, 2], true_N=t[:, 3:5],
            sensed_N=t[:, 5:7], phase_pct=t[:, 7], code=t[:, 8].astype(np.int64),
            stance_pct=np.array(stance_pct[i][:n_strides]), detected_s=detected,
            walk_label=t[np.searchsorted(t[:, 1], np.arange(n_strides)), 9].astype(np.int64),
        ))
    return records


@dataclass
class StrideScores:
    """Per true stride of one ankle: its label, event errors (s, NaN: missed or no truth) and
    the false strikes inside it."""

    labels: list[str]
    errors_s: np.ndarray  # (strides, 4)
    false_strikes: np.ndarray  # (strides,)
    duration_s: np.ndarray


def score_strides(record: EventRecord, labels: list[str]) -> StrideScores:
    """Match the detected strides to the true ones and take the errors (module doc)."""
    truth = true_events(
        record.time_s, record.stride, record.gait_pct, record.stance_pct,
        record.true_N[:, 0], record.true_N[:, 1],
    )
    starts = np.append(truth[1:, HS], record.time_s[-1])
    duration = starts - truth[:, HS]
    match = match_strides(truth, record.detected_s, duration)
    errors = np.full(truth.shape, np.nan)
    hit = match >= 0
    errors[hit] = record.detected_s[match[hit]] - truth[hit]
    unmatched = np.setdiff1d(np.arange(record.detected_s.shape[0]), match[hit])
    strikes = record.detected_s[unmatched, HS]
    inside = np.searchsorted(truth[:, HS], strikes, side="right") - 1
    false = np.bincount(inside[inside >= 0], minlength=truth.shape[0])[: truth.shape[0]]
    return StrideScores(labels[: truth.shape[0]], errors, false, duration)


def groups_of(labels: list[str]) -> list[list[str]]:
    """The groups each stride belongs to: its label, AROUND for the STRIDES_AROUND strides
    either side of each change of label, AFTER_STANDING for the first stride after standing."""
    out = [[label] for label in labels]
    for k in range(1, len(labels)):
        if labels[k - 1] == STANDING and labels[k] != STANDING:
            out[k].append(AFTER_STANDING)
        if labels[k] != labels[k - 1]:
            for j in range(max(0, k - STRIDES_AROUND), min(len(labels), k + STRIDES_AROUND)):
                if AROUND not in out[j]:
                    out[j].append(AROUND)
    return out


def summarise(records: list[EventRecord], labels: list[list[str]], stance: StanceConfig) -> dict[str, dict]:
    """Scores per group (module doc) over ankles; `labels[i][k]` names ankle i's stride k."""
    acc: dict[str, dict[str, list]] = {}
    for record, ankle_labels in zip(records, labels):
        scores = score_strides(record, ankle_labels)
        step_groups = groups_of(scores.labels)
        truth_code = classify(record.true_N[:, 0], record.true_N[:, 1], stance)
        phase_err = phase_error_pct(record.phase_pct, record.gait_pct)
        for k, groups in enumerate(step_groups):
            rows = record.stride == k
            for g in groups:
                a = acc.setdefault(g, {"errors": [], "phase": [], "agree": [], "false": [], "seconds": []})
                a["errors"].append(scores.errors_s[k])
                a["phase"].append(phase_err[rows])
                a["agree"].append(record.code[rows] == truth_code[rows])
                a["false"].append(scores.false_strikes[k])
                a["seconds"].append(scores.duration_s[k])
    out = {}
    for g, a in acc.items():
        errors = np.array(a["errors"])
        phase = np.abs(np.concatenate(a["phase"]))
        phase = phase[np.isfinite(phase)]
        out[g] = {
            "strides": len(a["errors"]),
            **{e: timing_summary(errors[:, k]) for k, e in enumerate(EVENTS)},
            "phase_median_abs_pct": float(np.median(phase)) if phase.size else np.nan,
            "phase_p95_abs_pct": float(np.percentile(phase, 95)) if phase.size else np.nan,
            "stance_agreement_pct": 100.0 * float(np.mean(np.concatenate(a["agree"]))),
            "false_strikes": int(np.sum(a["false"])),
            "seconds": float(np.sum(a["seconds"])),
        }
    return out
