"""`ankle calibrate`: fit the feedforward schedule's four points to the reference (scipy).

The paper gives the schedule only in words (low at heel contact, higher for dorsiflexion
control, high in mid-stance, low in late stance). This finds the four gait % and damper angles
that minimise the 10-55 % tracking RMSE of the nominal stride under the servo's slew and
latency, by differential evolution (global, seeded) with a local polish.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import OptimizeResult, differential_evolution

from agents.controllers import FeedforwardController
from agents.project_config import ProjectConfig
from agents.rollout import run_strides
from envs.env_config import FeedforwardConfig, FeedforwardPoint
from envs.simulator import AnkleBatch

# Search box: gait % of points 2..4 (point 1 sits at heel strike); the four damper angles span
# the configured valve range.
PCT_BOUNDS = [(1.0, 30.0), (10.0, 50.0), (40.0, 70.0)]


def schedule_from_vector(x: np.ndarray) -> FeedforwardConfig:
    """The search vector (three gait %, four damper angles) as a schedule."""
    pct = np.concatenate([[0.0], np.sort(x[:3])])
    pct = pct + 1e-3 * np.arange(4)  # keep the points strictly increasing
    return FeedforwardConfig(points=[
        FeedforwardPoint(gait_pct=float(p), damper_deg=float(d)) for p, d in zip(pct, x[3:])
    ])


def schedule_rmse(batch: AnkleBatch, cfg: ProjectConfig, schedule: FeedforwardConfig) -> float:
    """10-55 % RMSE (deg) of one nominal stride under a schedule (the search's objective)."""
    batch.reset(seeds=[cfg.seed])
    run = run_strides(batch, FeedforwardController(batch.damper, schedule), 1)[0]
    return run.metrics[0]["rmse_10_55_deg"]


def calibrate_schedule(
    cfg: ProjectConfig, max_iterations: int = 40, seed: int = 0, progress: bool = True
) -> tuple[FeedforwardConfig, float]:
    """The best schedule found and its 10-55 % RMSE (deg)."""
    batch = AnkleBatch(cfg.dynamics(), n_envs=1)
    generation, last = [0], [np.inf]

    def objective(x: np.ndarray) -> float:
        return schedule_rmse(batch, cfg, schedule_from_vector(x))

    def report(intermediate_result: OptimizeResult) -> None:
        generation[0] += 1
        last[0] = float(intermediate_result.fun)
        if progress:
            print(f"  generation {generation[0]:3d}: best RMSE 10-55 % = "
                  f"{intermediate_result.fun:.3f} deg", flush=True)

    damper_bounds = [(0.0, cfg.damper.adjustment_max_deg)] * 4
    result = differential_evolution(
        objective, PCT_BOUNDS + damper_bounds, maxiter=max_iterations, popsize=12, seed=seed,
        tol=1e-6, polish=True, callback=report,
    )
    if progress and result.fun != last[0]:  # the local polish moved the best candidate
        print(f"  polish (L-BFGS-B from the best candidate): best RMSE 10-55 % = {result.fun:.3f} deg",
              flush=True)
    return schedule_from_vector(result.x), float(result.fun)
