"""Sensing experiments that need the gait model or several sessions: labelled datasets from the
simulator under a loading protocol, leave-one-session-out validation of a force-model recipe,
and the gait-protocol walk that shows re-zeroing in swing against drift and temperature.
(sensing/ cannot import the gait model, so these live on the agents' side.)
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agents.project_config import ProjectConfig
from sensing.datasets import Dataset
from sensing.sensing_config import FootSensingConfig, ForceModelRecipe

PROTOCOLS = ("instron", "cyclic", "gait")


def gait_forces(cfg: ProjectConfig, strides: int, seed: int, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """(T, 2) rearfoot and forefoot forces of consecutive strides from the gait model, and the
    first sample of each stride (strides + 1 bounds)."""
    from envs.gait import PCT_GRID, GaitModel

    if strides < 1:
        raise ValueError(f"--strides {strides}: the gait protocol needs at least 1 stride")
    gait = GaitModel(cfg.gait)
    rng = np.random.default_rng(seed)
    parts, bounds = [], [0]
    for _ in range(strides):
        s = gait.sample_stride(rng)
        n = int(s.duration_s * rate_hz)
        pct = 100.0 * np.arange(n) / n
        parts.append(
            np.column_stack(
                [np.interp(pct, PCT_GRID, s.force_rear_N), np.interp(pct, PCT_GRID, s.force_fore_N)]
            )
        )
        bounds.append(bounds[-1] + n)
    return np.concatenate(parts), np.asarray(bounds)


def synth_dataset(cfg: ProjectConfig, protocol: str, module: str, strides: int, seed: int) -> Dataset:
    """A labelled dataset from the magnetometer simulator under one loading protocol."""
    from sensing.datasets import cyclic_force_profile, instron_force_profile, synthesize

    rate = cfg.sensing.sample_rate_hz
    if protocol == "instron":
        forces = instron_force_profile(rate_hz=rate)[:, None]
    elif protocol == "cyclic":
        forces = cyclic_force_profile(rate_hz=rate)[:, None]
    else:
        forces, _ = gait_forces(cfg, strides, seed, rate)
    channels = synthesize(forces, cfg.sensing.foot, rate, seed)
    k = 0 if module == "rear" or forces.shape[1] == 1 else 1
    n = channels.shape[1] // forces.shape[1]
    t = np.arange(forces.shape[0]) / rate
    return Dataset(t, forces[:, k], channels[:, k * n : (k + 1) * n])


# ---- leave-one-session-out -------------------------------------------------------------


@dataclass
class HeldOut:
    """One held-out session's figures (force in the data's unit, % of that session's peak), and
    the validation RMSE inside the training sessions (% of their peak): the figure to choose a
    recipe by, since the held-out session must not choose it."""

    name: str
    rmse: float
    mae: float
    rmse_pct_full_scale: float
    validation_pct_full_scale: float


def leave_one_session_out(sessions: dict[str, Dataset], recipe: ForceModelRecipe) -> list[HeldOut]:
    """Train on all sessions but one, test on that one, for each session in turn."""
    from sensing.force_model import error_figures, predict, train_force_model

    if len(sessions) < 2:
        raise ValueError(f"--data: {len(sessions)} session(s); leave-one-session-out needs at least 2")
    out = []
    for name, test in sessions.items():
        train = Dataset.concatenate([ds for other, ds in sessions.items() if other != name])
        model, report, _ = train_force_model(train, recipe)
        fig = error_figures(predict(model, test), test.force_N, float(np.max(np.abs(test.force_N))))
        validation = 100.0 * report.validation_rmse / float(np.max(np.abs(train.force_N)))
        out.append(HeldOut(name, fig["rmse"], fig["mae"], fig["rmse_pct_full_scale"], validation))
    return out


# ---- the gait-protocol walk ------------------------------------------------------------


@dataclass
class WalkResult:
    """Per-stride force RMSE (N, both modules) with and without re-zeroing, and the share of
    control steps whose stance label equals the label of the true forces."""

    rmse_rezero_N: np.ndarray
    rmse_fixed_N: np.ndarray
    stance_agreement_rezero: float
    stance_agreement_fixed: float
    us_per_frame: float

    def ratio(self, rmse: np.ndarray, n: int = 20) -> float:
        """RMSE over the last n strides over the first n (pooled squared errors)."""
        return float(np.sqrt(np.mean(rmse[-n:] ** 2)) / np.sqrt(np.mean(rmse[:n] ** 2)))


def walk_foot(
    foot: FootSensingConfig, drift_uT_per_s: float, swing_degC: float, creep: float
) -> FootSensingConfig:
    """The walk's sensor: the configured foot plus steady drift, a temperature swing over the
    walk and lattice creep."""
    out = foot.model_copy(deep=True)
    out.magnetometer.drift_uT_per_s = drift_uT_per_s
    out.magnetometer.temperature_swing_degC = swing_degC
    out.lattice.creep_fraction = creep
    return out


def walk(
    cfg: ProjectConfig,
    model_dir: Path,
    foot: FootSensingConfig,
    strides: int,
    seed: int,
    temperature_known: bool = True,
) -> WalkResult:
    """One session: the start-up tare over `sensing.tare.tare_s` of rest, then `strides` strides
    through the pipeline, once re-zeroing in swing and once holding the tare's reference; the
    frames carry the temperature (corrected for) if `temperature_known`."""
    import time

    from sensing.magnetometer import FootSensor, SensorSession
    from sensing.pipeline import SensingPipeline
    from sensing.stance import classify

    rate = cfg.sensing.sample_rate_hz
    forces, bounds = gait_forces(cfg, strides, seed, rate)
    session = SensorSession(FootSensor(foot), rate, np.random.default_rng(seed + 1))
    rest = session.read(np.zeros((max(2, int(round(cfg.sensing.tare.tare_s * rate))), 2)))
    temperature = session.temperature_degC(len(forces))
    frames = session.read(forces, temperature_degC=temperature)
    truth = classify(forces[:, 0], forces[:, 1], cfg.sensing.stance)
    results = []
    for rezero in (True, False):
        tare = cfg.sensing.tare.model_copy(update={"rezero": rezero})
        pipeline = SensingPipeline.load(
            model_dir / "rear",
            model_dir / "fore",
            cfg.sensing.stance,
            tare,
            rate,
            foot.magnetometer.full_scale_uT,
        )
        pipeline.tare(rest)
        t0 = time.perf_counter()
        estimate, codes = pipeline.stream(frames, temperature if temperature_known else None)
        us = (time.perf_counter() - t0) / len(frames) * 1e6
        sq = ((estimate - forces) ** 2).sum(axis=1) / 2.0
        rmse = np.sqrt(np.add.reduceat(sq, bounds[:-1]) / np.diff(bounds))
        results.append((rmse, float(np.mean(codes == truth)), us))
    (r_on, a_on, us), (r_off, a_off, _) = results
    return WalkResult(r_on, r_off, a_on, a_off, us)
