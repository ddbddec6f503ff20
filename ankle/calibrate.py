"""`ankle calibrate`: fit the feedforward schedule's four points to the reference (scipy).

The paper gives the schedule only in words (low at heel contact, higher for dorsiflexion
control, high in mid-stance, low in late stance). This finds the four gait % and damper angles
that minimise the 10-55 % tracking RMSE of the nominal stride under the servo's slew and
latency, by differential evolution (global, seeded) with a local polish.

`calibrate_mode_aware` (`ankle calibrate --per-mode`) does the same for each class of the
`mode-aware` baseline (MODE_CLASSES: level walking at three speeds, ramps and stairs up and
down), each on the second stride of its own walk mode (the first starts from rest) scored
over that mode's window (`rmse_mode_deg`), then places each class's centroid in MODE_FEATURES: the mean of the
features its own strides show under its own schedule (subjects of the training walks'
ranges), and each feature's scale: its within-class SD, pooled.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import OptimizeResult, differential_evolution

from agents.controllers import FeedforwardController
from agents.mode_aware import stride_feature_vector
from agents.project_config import MODE_FEATURES, ModeAwareConfig, ModeClass, ProjectConfig
from agents.rollout import reading_of, run_strides
from envs.env_config import FeedforwardConfig, FeedforwardPoint, WalkConfig, WalkSegment
from envs.env_core import episode_generator, reset_episodes
from envs.sensed_events import EventDetector
from envs.simulator import AnkleBatch
from envs.walks import WalkPlan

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


# The mode-aware baseline's classes: the walk segment each is calibrated on (mode, speed).
MODE_CLASSES: dict[str, WalkSegment] = {
    "level_slow": WalkSegment(mode="level", speed_m_s=0.9, strides=1),
    "level": WalkSegment(mode="level", speed_m_s=1.3, strides=1),
    "level_fast": WalkSegment(mode="level", speed_m_s=1.8, strides=1),
    **{
        m: WalkSegment(mode=m, strides=1)
        for m in ("ramp_ascent", "ramp_descent", "stairs_ascent", "stairs_descent")
    },
}
STEADY_STRIDES = 2  # a class's schedule is scored on the second stride of its mode
FEATURE_SEEDS = range(8)  # subjects per class whose strides place its centroid
FEATURE_STRIDES = 6  # strides each (the first, from rest, is not read)


def schedule_rmse(
    batch: AnkleBatch, cfg: ProjectConfig, schedule: FeedforwardConfig, walk: WalkPlan | None = None
) -> float:
    """RMSE (deg) of one nominal stride under a schedule (the search's objective): 10-55 % of
    the first stride, or over the walk mode's own window on the last stride of a `walk` (the
    per-mode calibration walks STEADY_STRIDES: a schedule fitted to the first stride alone,
    from rest, may serve the strides after it badly)."""
    batch.reset(seeds=[cfg.seed], walks=None if walk is None else [walk])
    n = 1 if walk is None else walk.strides
    run = run_strides(batch, FeedforwardController(batch.damper, schedule), n)[0]
    return run.metrics[-1]["rmse_10_55_deg" if walk is None else "rmse_mode_deg"]


def calibrate_schedule(
    cfg: ProjectConfig, max_iterations: int = 40, seed: int = 0, progress: bool = True,
    segment: WalkSegment | None = None,
) -> tuple[FeedforwardConfig, float]:
    """The best schedule found and its RMSE (deg): 10-55 % of the configured gait, or over
    the mode's window on a stride of `segment`'s mode."""
    batch = AnkleBatch(cfg, n_envs=1)
    generation, last = [0], [np.inf]
    plan = None
    if segment is not None:
        steady = segment.model_copy(update={"strides": STEADY_STRIDES})
        plan = batch.walk_library.plan([steady], STEADY_STRIDES, batch.gait.cfg.walking_speed_m_s or 1.3)

    window = "10-55 %" if plan is None else f"over the {segment.mode} window"

    def objective(x: np.ndarray) -> float:
        return schedule_rmse(batch, cfg, schedule_from_vector(x), plan)

    def report(intermediate_result: OptimizeResult) -> None:
        generation[0] += 1
        last[0] = float(intermediate_result.fun)
        if progress:
            print(f"  generation {generation[0]:3d}: best RMSE {window} = "
                  f"{intermediate_result.fun:.3f} deg", flush=True)

    damper_bounds = [(0.0, cfg.damper.adjustment_max_deg)] * 4
    result = differential_evolution(
        objective, PCT_BOUNDS + damper_bounds, maxiter=max_iterations, popsize=12, seed=seed,
        tol=1e-6, polish=True, callback=report,
    )
    if progress and result.fun != last[0]:  # the local polish moved the best candidate
        print(f"  polish (L-BFGS-B from the best candidate): best RMSE {window} = {result.fun:.3f} deg",
              flush=True)
    return schedule_from_vector(result.x), float(result.fun)


def class_features(cfg: ProjectConfig, segment: WalkSegment, schedule: FeedforwardConfig) -> np.ndarray:
    """MODE_FEATURES of the strides (rows) a class's subjects walk under its own schedule on
    the sensed phase: the training walks' subject ranges, the first stride (from rest) left out."""
    from agents.scenario_runs import load_scenario

    randomisation = load_scenario("walks").randomisation
    batch = AnkleBatch(cfg, n_envs=len(FEATURE_SEEDS))
    walk = WalkConfig(segments=[segment.model_copy(update={"strides": FEATURE_STRIDES + 1})])
    reset_episodes(batch, randomisation, [episode_generator(s) for s in FEATURE_SEEDS],
                   np.arange(batch.n_envs), walk=walk)
    controller = FeedforwardController(batch.damper, schedule, "sensed", cfg.controllers.phase_estimate)
    controller.reset(batch.n_envs)
    detector = EventDetector(cfg.sensing.stance, cfg.controllers.phase_estimate)
    detector.reset(batch.n_envs)
    while (batch.stride_count < FEATURE_STRIDES + 1).any():
        r = reading_of(batch)
        detector.update(r.time_s, r.force_rear_N, r.force_fore_N, r.theta_deg)
        batch.step(controller.act(r))
    return np.array([stride_feature_vector(s) for strides in detector.strides for s in strides[1:]])


def calibrate_mode_aware(
    cfg: ProjectConfig, max_iterations: int = 40, seed: int = 0, progress: bool = True
) -> tuple[ModeAwareConfig, dict[str, float]]:
    """Every class's schedule and centroid, and the feature scales (module doc); with each
    class's best RMSE over its mode's window (deg)."""
    classes, rmse, features = {}, {}, {}
    for name, segment in MODE_CLASSES.items():
        if progress:
            speed = f" at {segment.speed_m_s} m/s" if segment.speed_m_s else ""
            print(f"class {name} ({segment.mode}{speed}):", flush=True)
        schedule, rmse[name] = calibrate_schedule(cfg, max_iterations, seed, progress, segment)
        features[name] = class_features(cfg, segment, schedule)
        classes[name] = ModeClass(mode=segment.mode, speed_m_s=segment.speed_m_s, schedule=schedule,
                                  centroid=np.nanmean(features[name], axis=0).tolist())
    centred = np.concatenate([f - np.nanmean(f, axis=0) for f in features.values()])
    scale = np.maximum(np.nanstd(centred, axis=0), 1e-3)
    mode_aware = cfg.controllers.mode_aware.model_copy(
        update={"classes": classes, "feature_scale": scale.tolist()}
    )
    return ModeAwareConfig.model_validate(mode_aware.model_dump()), rmse


def _rounded(tree: object, digits: int = 4) -> object:
    """Floats of a dumped section to `digits` decimals (a readable YAML file)."""
    if isinstance(tree, dict):
        return {k: _rounded(v, digits) for k, v in tree.items()}
    if isinstance(tree, list):
        return [_rounded(v, digits) for v in tree]
    return round(tree, digits) if isinstance(tree, float) else tree


def mode_aware_yaml(mode_aware: ModeAwareConfig, rmse: dict[str, float], command: str) -> str:
    """What the calibration found of the `controllers.mode_aware` section (classes and feature
    scales) as YAML, to paste into a configuration."""
    import yaml

    header = [f"# {command}", "# best RMSE over each mode's window (deg): "
              + ", ".join(f"{k} {v:.3f}" for k, v in rmse.items()),
              f"# centroids in {', '.join(MODE_FEATURES)}"]
    section = _rounded(mode_aware.model_dump(mode="json", include={"classes", "feature_scale"}))
    body = yaml.safe_dump({"controllers": {"mode_aware": section}},
                          sort_keys=False, default_flow_style=None, width=110)
    return "\n".join(header) + "\n" + body
