"""Run a controller on a batch of simulated ankles and record what happened, step by step.

The recorded trajectory has the columns of `trajectory.csv` (TRAJECTORY_COLUMNS) at the
control rate, plus the bookkeeping needed for per-stride metrics.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agents.controllers import Controller, ControllerInput
from envs.metrics import stride_metrics
from envs.simulator import (
    S_DAMPER_DEG,
    S_DAMPING,
    S_ENERGY,
    S_HITS,
    S_OMEGA,
    S_SERVO,
    S_THETA,
    S_TRAVEL,
    AnkleBatch,
)
from envs.walks import NOT_A_WALK

TRAJECTORY_COLUMNS = (
    "time_s", "gait_pct", "theta_deg", "theta_dot_deg_s", "theta_ref_deg", "tau_ext_Nm",
    "servo_cmd_deg", "servo_deg", "damper_deg", "damping_Ns_per_m", "force_rear_N",
    "force_fore_N",
)


class NonFiniteCommandError(ValueError):
    """A controller commanded NaN or inf: its results would be `nan`, so the run stops."""


def check_finite_commands(command: np.ndarray, controller: Controller, time_s: np.ndarray) -> None:
    """Count this step's non-finite commands (one per ankle) and stop the run at the first:
    a broken policy must not print `nan +- 0.00` and exit 0."""
    bad = ~np.isfinite(command)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        raise NonFiniteCommandError(
            f"{controller.name}: {int(bad.sum())} of {command.size} actions were NaN or infinite "
            f"at t={float(time_s[first]):.3f} s (first in ankle {first}); stopped, nothing written"
        )


@dataclass
class Trajectory:
    """One ankle's run: `rows` (steps x TRAJECTORY_COLUMNS), stride index of each row, the
    stride metrics and the label of each row (envs.walks.STRIDE_LABELS: the mode or transition
    its stride belongs to; NOT_A_WALK outside walks), the simulator's truth."""

    rows: np.ndarray
    stride: np.ndarray
    metrics: list[dict[str, float]]
    label: np.ndarray | None = None

    def stride_labels(self) -> list[int]:
        """The label of each stride (NOT_A_WALK for all when the run kept none)."""
        if self.label is None:
            return [NOT_A_WALK] * len(self.metrics)
        return [int(self.label[self.stride == k][0]) for k in range(len(self.metrics))]

    def column(self, name: str) -> np.ndarray:
        """One TRAJECTORY_COLUMNS column over the run."""
        return self.rows[:, TRAJECTORY_COLUMNS.index(name)]


def reading_of(batch: AnkleBatch) -> ControllerInput:
    """What every ankle's sensors read at its current control step (forces as sensed)."""
    s = batch.state
    return ControllerInput(
        time_s=batch.time_s.copy(),
        gait_pct=batch.current(batch.gait_pct),
        force_rear_N=batch.current(batch.sensed_rear_N),
        force_fore_N=batch.current(batch.sensed_fore_N),
        theta_deg=np.degrees(s[:, S_THETA]),
        theta_dot_deg_s=np.degrees(s[:, S_OMEGA]),
        last_command_deg=batch.last_command_deg.copy(),
    )


def run_strides(batch: AnkleBatch, controller: Controller, n_strides: int) -> list[Trajectory]:
    """Run every ankle of an already reset batch for n_strides strides; one Trajectory each."""
    n = batch.n_envs
    controller.reset(n)
    controller.plan(batch, n_strides)
    rows: list[np.ndarray] = []
    stride_of_row: list[np.ndarray] = []
    label_of_row: list[np.ndarray] = []
    bookkeeping: list[np.ndarray] = []
    stance_pct: list[list[float]] = [[] for _ in range(n)]
    for i in range(n):
        stance_pct[i].append(batch.current_stance_pct[i])
    while (batch.stride_count < n_strides).any():
        reading = reading_of(batch)
        ref = batch.current(batch.theta_ref_deg)
        tau = batch.current(batch.tau_ext_Nm)
        true_rear, true_fore = batch.current(batch.force_rear_N), batch.current(batch.force_fore_N)
        stride_now = batch.stride_count.copy()
        label_now = batch.stride_label.copy()
        command = np.asarray(controller.act(reading), dtype=float)
        check_finite_commands(command, controller, reading.time_s)
        done = batch.step(command)
        s = batch.state
        rows.append(np.column_stack([
            reading.time_s, reading.gait_pct, reading.theta_deg, reading.theta_dot_deg_s, ref,
            tau, command, s[:, S_SERVO], s[:, S_DAMPER_DEG], s[:, S_DAMPING], true_rear, true_fore,
        ]))
        stride_of_row.append(stride_now)
        label_of_row.append(label_now)
        bookkeeping.append(s[:, [S_HITS, S_TRAVEL, S_ENERGY]].copy())
        for i in np.flatnonzero(done):
            stance_pct[i].append(batch.current_stance_pct[i])
    table = np.stack(rows, axis=1)  # (n, steps, columns)
    strides = np.stack(stride_of_row, axis=1)
    labels = np.stack(label_of_row, axis=1)
    totals = np.stack(bookkeeping, axis=1)
    return [
        _trajectory(table[i], strides[i], labels[i], totals[i], stance_pct[i], n_strides) for i in range(n)
    ]


def _trajectory(
    rows: np.ndarray, strides: np.ndarray, labels: np.ndarray, totals: np.ndarray, stance: list[float],
    n: int,
) -> Trajectory:
    keep = strides < n
    rows, strides, labels, totals = rows[keep], strides[keep], labels[keep], totals[keep]
    metrics = []
    previous = np.zeros(3)
    col = TRAJECTORY_COLUMNS.index
    for k in range(n):
        sel = strides == k
        end = totals[sel][-1]
        hits, travel, energy = end - previous
        previous = end
        r = rows[sel]
        metrics.append(stride_metrics(
            r[:, col("gait_pct")], r[:, col("theta_deg")], r[:, col("theta_ref_deg")],
            stance[k], hits, travel, energy, r[:, col("theta_dot_deg_s")], int(labels[sel][0]),
        ))
    return Trajectory(rows=rows, stride=strides, metrics=metrics, label=labels)


def mean_metrics(metrics: list[dict[str, float]]) -> dict[str, float]:
    """Each metric's mean over strides (empty for no strides)."""
    return {k: float(np.mean([m[k] for m in metrics])) for k in metrics[0]} if metrics else {}
