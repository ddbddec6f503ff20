"""How the simulated prototype senses its plantar forces, stride by stride.

The gait input prescribes each stride's true rearfoot and forefoot forces before the stride
starts (they do not depend on the damper), so the sensed forces of a whole stride are made at
once when the stride is drawn, in numpy, and the environment only reads a table per step:

- `GaussianForceSensing`: true force + the subject's offset + drift x time + white noise;
- `MagnetometerForceSensing`: the full stack of the prototype: the magnetometer simulator
  turns the two modules' forces into 30 raw channels, and the sensing pipeline (force MLPs,
  tare, re-zeroing in swing) turns them back into forces. Each episode is one sensor session
  (its own offset, temperature path, drift and creep), read stride after stride.

A session is an object the simulator holds, one per ankle: `open_session(rng)` makes one when
an episode starts (the ankle's sensor generator is new), and it lives as long as the ankle
keeps it, with no table keyed by generator identity behind it.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Protocol

import numpy as np

from envs.env_config import DynamicsConfig, ObservationConfig
from sensing.datasets import Dataset, instron_force_profile, synthesize
from sensing.force_model import save_model, train_force_model
from sensing.magnetometer import FootSensor, SensorSession
from sensing.pipeline import SensingPipeline
from sensing.sensing_config import FootSensingConfig, ForceModelRecipe, StanceConfig, TareConfig

DEFAULT_CACHE_DIR = Path.home() / ".cache" / "semi-active-ankle" / "force-models"


class ForceSession(Protocol):
    """One sensor session (an episode of one ankle): senses that ankle's strides in order."""

    rng: np.random.Generator  # where the session draws its randomness (a clone copies it)

    def sense(
        self, true_N: np.ndarray, t0_s: float, dt_s: float, noise_N: float, offset_N: float,
        drift_N_per_s: float,
    ) -> np.ndarray:
        """Sensed (steps, 2) [rear, fore] forces for true forces (steps, 2) starting at t0_s."""
        ...


class ForceSensing(Protocol):
    """How the env turns a stride's true plantar forces into the forces a controller senses."""

    def open_session(self, rng: np.random.Generator) -> ForceSession:
        """A new session drawing from `rng` (opening draws nothing: the first stride does)."""
        ...


class GaussianSession:
    """Additive sensor error with the subject's noise SD, offset and drift (see module doc)."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng

    def sense(
        self, true_N: np.ndarray, t0_s: float, dt_s: float, noise_N: float, offset_N: float,
        drift_N_per_s: float,
    ) -> np.ndarray:
        sensed = self.rng.standard_normal(true_N.shape)
        sensed *= noise_N
        sensed += true_N
        if offset_N or drift_N_per_s:
            sensed += (offset_N + drift_N_per_s * (t0_s + dt_s * np.arange(true_N.shape[0])))[:, None]
        return sensed


class GaussianForceSensing:
    """Sessions of additive Gaussian error (`GaussianSession`)."""

    def open_session(self, rng: np.random.Generator) -> GaussianSession:
        return GaussianSession(rng)


class MagnetometerSession:
    """One episode's sensor session through the magnetometer simulator and the pipeline.

    Its first stride starts the session: a seed drawn from `rng` gives the chips' offsets,
    temperature path and noise, and the start-up tare reads `TareConfig.tare_s` of simulated
    rest (as `ankle deploy --tare-s` does); then the strides are read in order through the same
    `SensingPipeline.process` as the deployer, so the reference re-zeroes in swing. The
    subject's Gaussian terms are not added: the sensor's imperfections are in the simulator's
    configuration.
    """

    def __init__(self, owner: MagnetometerForceSensing, rng: np.random.Generator) -> None:
        self.owner, self.rng = owner, rng
        self.sensor_session: SensorSession | None = None
        self.pipeline: SensingPipeline | None = None

    def _start(self) -> tuple[SensorSession, SensingPipeline]:
        o = self.owner
        session = SensorSession(o.sensor, o.rate_hz, np.random.default_rng(int(self.rng.integers(2**63))))
        pipeline = o.pipeline.fresh()
        rest = int(round(o.tare.tare_s * o.rate_hz))
        if rest >= 2:
            pipeline.tare(session.read(np.zeros((rest, 2))), check_unloaded=False)  # zero load
        self.sensor_session, self.pipeline = session, pipeline
        return session, pipeline

    def sense(
        self, true_N: np.ndarray, t0_s: float, dt_s: float, noise_N: float, offset_N: float,
        drift_N_per_s: float,
    ) -> np.ndarray:
        if self.sensor_session is None or self.pipeline is None:
            session, pipeline = self._start()
        else:
            session, pipeline = self.sensor_session, self.pipeline
        temperature = session.temperature_degC(true_N.shape[0])  # the frames carry it, as on the prototype
        forces, _ = pipeline.stream(session.read(true_N, temperature_degC=temperature), temperature)
        return forces


class MagnetometerForceSensing:
    """Sessions through the magnetometer simulator and one set of force models (module doc)."""

    def __init__(
        self,
        foot: FootSensingConfig,
        pipeline: SensingPipeline,
        rate_hz: float,
        tare: TareConfig | None = None,
    ) -> None:
        self.foot = foot
        self.pipeline = pipeline
        self.rate_hz = rate_hz
        self.tare = tare or TareConfig()
        self.sensor = FootSensor(foot)

    def open_session(self, rng: np.random.Generator) -> MagnetometerSession:
        return MagnetometerSession(self, rng)


def default_force_model_dir(
    dynamics: DynamicsConfig,
    foot: FootSensingConfig,
    recipe: ForceModelRecipe,
    cache_dir: Path = DEFAULT_CACHE_DIR,
    rate_hz: float = 100.0,
) -> Path:
    """Where `default_force_models` keeps the models for this foot (made or not): a hash of
    everything that shapes them. The deployer looks here and never trains."""
    key = json.dumps(
        [
            dynamics.gait.model_dump(mode="json"),
            foot.model_dump(mode="json", exclude={"perturbation"}),  # trained without them
            recipe.model_dump(mode="json"),
            rate_hz,
        ],
        sort_keys=True,
    )
    return Path(cache_dir) / hashlib.sha256(key.encode()).hexdigest()[:16]


def default_force_models(
    dynamics: DynamicsConfig,
    foot: FootSensingConfig,
    recipe: ForceModelRecipe,
    cache_dir: Path = DEFAULT_CACHE_DIR,
    rate_hz: float = 100.0,
) -> Path:
    """Directory with rear/ and fore/ models trained on simulated bench and gait loading for
    this foot, made once and cached under a hash of everything that shaped it."""
    out = default_force_model_dir(dynamics, foot, recipe, cache_dir, rate_hz)
    if (out / "fore" / "weights.npz").is_file():
        return out
    from envs.gait import PCT_GRID, GaitModel

    gait = GaitModel(dynamics.gait)
    rng = np.random.default_rng(recipe.seed)
    parts = []
    for mass in np.linspace(50.0, 110.0, 7):  # the randomised scenarios' range of body mass
        for _ in range(3):
            s = gait.sample_stride(rng, body_mass_kg=float(mass), variability=1.0)
            pct = np.linspace(0.0, 100.0, int(s.duration_s * rate_hz))
            parts.append(
                np.column_stack(
                    [np.interp(pct, PCT_GRID, s.force_rear_N), np.interp(pct, PCT_GRID, s.force_fore_N)]
                )
            )
    bench = instron_force_profile(max_N=float(np.concatenate(parts).max()) + 50.0, rate_hz=rate_hz)
    parts.append(np.column_stack([bench, bench[::-1]]))
    forces = np.concatenate(parts)
    channels = synthesize(forces, foot.unperturbed(), rate_hz, recipe.seed)
    t = np.arange(len(forces)) / rate_hz
    for k, module in enumerate(("rear", "fore")):
        print(
            f"training the {module}foot force model for the magnetometer environment (once; cached in {out})",
            flush=True,
        )
        ds = Dataset(t, forces[:, k], channels[:, 15 * k : 15 * (k + 1)])
        model, _, _ = train_force_model(ds, recipe)
        save_model(model, out / module)
    return out


def resolve_force_model_dir(
    obs: ObservationConfig,
    dynamics: DynamicsConfig,
    foot: FootSensingConfig | None = None,
    recipe: ForceModelRecipe | None = None,
) -> Path:
    """The force models the magnetometer sensing uses: the configured ones or the default."""
    if obs.force_model_dir is not None:
        return Path(obs.force_model_dir)
    return default_force_models(dynamics, foot or FootSensingConfig(), recipe or ForceModelRecipe())


def make_force_sensing(
    obs: ObservationConfig,
    dynamics: DynamicsConfig,
    foot: FootSensingConfig | None = None,
    recipe: ForceModelRecipe | None = None,
    stance: StanceConfig | None = None,
    tare: TareConfig | None = None,
) -> ForceSensing:
    """The configured sensing of plantar forces (simulation and training only: the default
    magnetometer models are trained here when missing, which a deploy never does)."""
    if obs.force_sensing == "gaussian":
        return GaussianForceSensing()
    foot = foot or FootSensingConfig()
    rate_hz = dynamics.integrator.control_rate_hz
    model_dir = resolve_force_model_dir(obs, dynamics, foot, recipe)
    pipeline = SensingPipeline.load(
        model_dir / "rear",
        model_dir / "fore",
        stance or StanceConfig(),
        tare,
        rate_hz,
        foot.magnetometer.full_scale_uT,
    )
    return MagnetometerForceSensing(foot, pipeline, rate_hz, tare)
