"""The oracle: with full knowledge of every stride, the servo commands that minimise the
early-to-mid-stance tracking error under the servo's travel, slew and latency.

No controller of this damper can do better than the true optimum, so the oracle marks the
limit in `ankle compare`. For each ankle, stride by stride, the command is parameterised by
knots every `knot_spacing_pct` of the gait cycle up to `last_knot_pct` (linear in between,
held after), bounded by the servo's travel; the slew limit and latency act in the simulator
itself, on copies of the ankle (`AnkleBatch.clone_ankle`), so the optimiser sees exactly what
the run will do. Differential evolution (scipy, vectorised: one copy of the ankle per
candidate) searches the knots; several restarts with different seeds report how far from
optimal the answer may be (`restart_spread_deg`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import differential_evolution

from agents.config import OracleConfig
from agents.controllers import Controller, ControllerInput
from envs.metrics import EARLY_MID_STANCE_PCT
from envs.simulator import S_THETA, AnkleBatch


@dataclass
class OracleReport:
    """Per ankle and stride: best RMSE (deg) and the spread of the restarts' best RMSEs."""

    best_rmse_deg: list[list[float]] = field(default_factory=list)
    restart_spread_deg: list[list[float]] = field(default_factory=list)


def knots_to_commands(knots_deg: np.ndarray, knot_pct: np.ndarray, gait_pct: np.ndarray) -> np.ndarray:
    """Servo commands (candidates, steps) from knot values (candidates, knots)."""
    return np.stack([np.interp(gait_pct, knot_pct, k) for k in knots_deg])


def stride_costs(start: AnkleBatch, commands_deg: np.ndarray) -> np.ndarray:
    """RMSE over 10-55 % of the current stride for each candidate command sequence, each run on
    its own copy of the single ankle in `start` (which is left untouched)."""
    n, steps = commands_deg.shape
    trial = start.clone_ankle(0, n)
    lo, hi = EARLY_MID_STANCE_PCT
    pct = trial.gait_pct[0, :steps]
    ref = trial.theta_ref_deg[0, :steps]
    window = (pct >= lo) & (pct <= hi)
    sq = np.zeros(n)
    for t in range(steps):
        if window[t]:  # theta before step t, as `ankle simulate` records it
            sq += (np.degrees(trial.state[:, S_THETA]) - ref[t]) ** 2
        trial.step(commands_deg[:, t])
    return np.sqrt(sq / max(int(window.sum()), 1))


def plan_ankle(start: AnkleBatch, n_strides: int, cfg: OracleConfig, report: OracleReport) -> np.ndarray:
    """Optimal commands (deg) for every control step of n_strides strides of the single ankle
    in `start` (advanced through them as it goes)."""
    servo = start.cfg.servo
    knot_pct = np.arange(0.0, cfg.last_knot_pct + 1e-9, cfg.knot_spacing_pct)
    bounds = [(servo.min_deg, servo.max_deg)] * len(knot_pct)
    planned, best_rmse, spread = [], [], []
    for _ in range(n_strides):
        steps = int(start.steps_in_stride[0])
        pct = start.gait_pct[0, :steps]

        def cost(x: np.ndarray, pct: np.ndarray = pct) -> np.ndarray:  # x: (knots, candidates)
            return stride_costs(start, knots_to_commands(np.atleast_2d(x.T), knot_pct, pct))

        results = [
            differential_evolution(
                cost, bounds, popsize=cfg.population_per_knot, maxiter=cfg.generations,
                seed=restart, vectorized=True, updating="deferred", polish=cfg.polish, tol=1e-4,
            )
            for restart in range(cfg.restarts)
        ]
        best = min(results, key=lambda r: r.fun)
        commands = knots_to_commands(best.x[None, :], knot_pct, pct)[0]
        best_rmse.append(float(best.fun))
        spread.append(float(max(r.fun for r in results) - best.fun))
        planned.append(commands)
        for t in range(steps):
            start.step(commands[t : t + 1])
    report.best_rmse_deg.append(best_rmse)
    report.restart_spread_deg.append(spread)
    return np.concatenate(planned)


class OracleController(Controller):
    """Plans on copies of the simulator before the run, then replays the plan."""

    name = "oracle"

    def __init__(self, cfg: OracleConfig) -> None:
        self.cfg = cfg
        self.report = OracleReport()
        self.plans: list[np.ndarray] = []

    def plan(self, batch: AnkleBatch, n_strides: int) -> None:
        self.report = OracleReport()
        self.plans = [
            plan_ankle(batch.clone_ankle(i, 1), n_strides, self.cfg, self.report)
            for i in range(batch.n_envs)
        ]
        self.step = 0

    def act(self, reading: ControllerInput) -> np.ndarray:
        if not self.plans:
            raise RuntimeError("oracle: plan() must run before act() (run_strides calls it)")
        t = self.step
        self.step += 1
        # past its plan (a longer run than planned) an ankle holds its last command
        return np.array([p[min(t, len(p) - 1)] for p in self.plans])
