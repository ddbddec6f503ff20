"""Policy bundles and the controller that runs one.

A bundle is one directory with everything deployment needs:
    model.zip          the Stable-Baselines3 model
    normalisation.json observation mean, variance, clip and epsilon of VecNormalize (or none)
    bundle.json        format version, algorithm, observation names and their configuration,
                       action definition (Box [-1, 1] onto the servo travel), force sensing
                       (and the force model files, copied into force_model/ when used),
                       project version and git commit
    config.yaml        the full project configuration the policy was trained with
`PolicyController` builds observations exactly as the environment does (`ObservationBuilder`),
normalises them with the saved statistics and maps the deterministic action onto the servo.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from importlib import metadata
from pathlib import Path

import numpy as np

from agents.config import ConfigError, ProjectConfig, dump_config
from agents.controllers import Controller, ControllerInput
from agents.train_config import algorithm_class
from envs.config import ObservationConfig
from envs.observation import ObservationBuilder, observation_names

BUNDLE_FORMAT = 1


def git_commit() -> str:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=Path(__file__).parent,
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        )
        return out.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def project_version() -> str:
    try:
        return metadata.version("semi-active-ankle")
    except metadata.PackageNotFoundError:
        return "unknown"


def normalisation_of(vecnormalize) -> dict | None:  # noqa: ANN001 - VecNormalize or None
    """VecNormalize's observation statistics as plain numbers (no pickle in a bundle)."""
    if vecnormalize is None or not vecnormalize.norm_obs:
        return None
    rms = vecnormalize.obs_rms
    return {
        "mean": rms.mean.tolist(),
        "var": rms.var.tolist(),
        "clip_obs": float(vecnormalize.clip_obs),
        "epsilon": float(vecnormalize.epsilon),
    }


def bundle_info(cfg: ProjectConfig, algorithm: str) -> dict:
    """bundle.json's content: what the policy observes and commands, and where it came from."""
    obs = cfg.env.observation
    return {
        "format_version": BUNDLE_FORMAT,
        "algorithm": algorithm,
        "observation": {"names": observation_names(obs), "config": obs.model_dump(mode="json")},
        "action": {
            "low": -1.0,
            "high": 1.0,
            "servo_min_deg": cfg.servo.min_deg,
            "servo_max_deg": cfg.servo.max_deg,
        },
        "sensing": {"force_sensing": obs.force_sensing},
        "control_rate_hz": cfg.integrator.control_rate_hz,
        "project_version": project_version(),
        "commit": git_commit(),
    }


def save_bundle(model, vecnormalize, cfg: ProjectConfig, algorithm: str, out: Path) -> Path:  # noqa: ANN001
    """Write a bundle atomically (a half-written bundle never replaces a whole one)."""
    out = Path(out)
    tmp = out.with_name(out.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    model.save(tmp / "model.zip")
    (tmp / "normalisation.json").write_text(json.dumps(normalisation_of(vecnormalize), indent=2))
    info = bundle_info(cfg, algorithm)
    obs = cfg.env.observation
    if obs.force_sensing == "magnetometer":  # the sensing model the observation was made with
        from envs.force_sensing import resolve_force_model_dir

        source = resolve_force_model_dir(obs, cfg.dynamics(), cfg.sensing.foot, cfg.sensing.force_model)
        shutil.copytree(source, tmp / "force_model")
        info["sensing"]["force_model_dir"] = "force_model"
    (tmp / "bundle.json").write_text(json.dumps(info, indent=2))
    dump_config(cfg, tmp / "config.yaml")
    if out.exists():
        shutil.rmtree(out)
    tmp.rename(out)
    return out


class PolicyController(Controller):
    """A trained policy as a controller (see module docstring)."""

    def __init__(
        self,
        model,
        info: dict,
        normalisation: dict | None,
        servo_min_deg: float,  # noqa: ANN001
        servo_max_deg: float,
        control_dt_s: float,
        name: str = "policy",
    ) -> None:
        self.model = model
        self.info = info
        self.name = name
        self.obs_cfg = ObservationConfig(**info["observation"]["config"])
        self.builder = ObservationBuilder(self.obs_cfg, control_dt_s)
        self.norm = normalisation
        self.servo_min_deg = servo_min_deg
        self.half_travel_deg = 0.5 * (servo_max_deg - servo_min_deg)

    @classmethod
    def load(cls, bundle_dir: str | Path, cfg: ProjectConfig, name: str | None = None) -> PolicyController:
        """Load a bundle for use under `cfg`; refuse one whose observation differs from what
        `cfg`'s environment provides (names, order, sensing)."""
        path = Path(bundle_dir)
        if not (path / "bundle.json").is_file():
            raise ConfigError(f"policy:{bundle_dir}: not a policy bundle (no bundle.json)")
        info = json.loads((path / "bundle.json").read_text())
        if info.get("format_version") != BUNDLE_FORMAT:
            raise ConfigError(
                f"policy:{bundle_dir}: bundle format {info.get('format_version')}, "
                f"this version reads {BUNDLE_FORMAT}"
            )
        check_observation(info, cfg.env.observation, str(bundle_dir))
        model = algorithm_class(info["algorithm"]).load(path / "model.zip", device="cpu")
        norm = json.loads((path / "normalisation.json").read_text())
        return cls(
            model,
            info,
            norm,
            cfg.servo.min_deg,
            cfg.servo.max_deg,
            cfg.integrator.control_dt_s,
            name or f"policy:{bundle_dir}",
        )

    @classmethod
    def from_model(cls, model, vecnormalize, cfg: ProjectConfig, algorithm: str) -> PolicyController:  # noqa: ANN001
        """The in-memory policy (during training) as a controller, statistics frozen now."""
        return cls(
            model,
            bundle_info(cfg, algorithm),
            normalisation_of(vecnormalize),
            cfg.servo.min_deg,
            cfg.servo.max_deg,
            cfg.integrator.control_dt_s,
        )

    def reset(self, n_envs: int) -> None:
        self.builder.reset(n_envs)

    def normalise(self, obs: np.ndarray) -> np.ndarray:
        if self.norm is None:
            return obs
        mean, var = np.asarray(self.norm["mean"]), np.asarray(self.norm["var"])
        clip = self.norm["clip_obs"]
        scaled = (obs - mean) / np.sqrt(var + self.norm["epsilon"])
        return np.clip(scaled, -clip, clip).astype(np.float32)

    def act_on_observation(self, obs: np.ndarray) -> np.ndarray:
        """Actions in [-1, 1] (n, 1) for raw observations (n, d), deterministic."""
        action, _ = self.model.predict(self.normalise(obs), deterministic=True)
        return np.clip(action, -1.0, 1.0)

    def act(self, reading: ControllerInput) -> np.ndarray:
        last_action = (reading.last_command_deg - self.servo_min_deg) / self.half_travel_deg - 1.0
        obs = self.builder.build(
            reading.force_rear_N,
            reading.force_fore_N,
            np.radians(reading.theta_deg),
            np.radians(reading.theta_dot_deg_s),
            np.clip(last_action, -1.0, 1.0),
        )
        action = self.act_on_observation(obs)[:, 0]
        return self.servo_min_deg + (action + 1.0) * self.half_travel_deg


def check_observation(info: dict, provided: ObservationConfig, source: str) -> None:
    """One-line error when the bundle's observation is not what the environment provides."""
    wanted = info["observation"]["names"]
    have = observation_names(provided)
    if wanted != have:
        raise ConfigError(
            f"policy:{source}: the policy observes {wanted} but the environment provides {have}; "
            "set env.observation as in the bundle's config.yaml"
        )
    trained = info["observation"]["config"]
    for key in ("force_sensing", "heel_strike_threshold_N"):
        if trained.get(key) != getattr(provided, key):
            raise ConfigError(
                f"policy:{source}: env.observation.{key}={getattr(provided, key)!r} but the "
                f"policy was trained with {trained.get(key)!r}"
            )
