"""The controller that runs a policy bundle (agents/bundle.py) or an in-training model.

`PolicyController` builds observations exactly as the environment does (`ObservationBuilder`),
normalises them with the saved statistics, runs the deterministic actor in numpy
(agents/numpy_policy.py; no torch, no pickle) and maps the action onto the servo.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from agents.bundle import bundle_info, load_bundle, normalisation_of
from agents.controllers import Controller, ControllerInput
from agents.numpy_policy import NumpyActor, actor_of, microseconds_per_call
from agents.project_config import ProjectConfig
from configs.schema import ConfigError, short_repr
from envs.env_config import ActionConfig, ObservationConfig, PhaseEstimateConfig
from envs.kernel_args import BoundKernel
from envs.observation import ObservationBuilder, observation_names
from envs.schedule import action_params, authorities, commands_from_actions

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm
    from stable_baselines3.common.vec_env import VecNormalize


class PolicyController(Controller):
    """A trained policy as a controller (see module docstring)."""

    def __init__(
        self,
        actor: NumpyActor,
        info: dict,
        normalisation: dict | None,
        cfg: ProjectConfig,
        name: str = "policy",
    ) -> None:
        self.actor = actor
        self.info = info
        self.name = name
        self.obs_cfg = ObservationConfig(**info["observation"]["config"])
        # the action as trained (bundles before residual actions: absolute), on the project's
        # schedule and servo: `command_from_action`, as in the environment's kernel
        self.action_cfg = ActionConfig(**info["action"].get("config", {}))
        phase = cfg.controllers.phase_estimate
        self.builder = ObservationBuilder(self.obs_cfg, cfg, phase, self.action_cfg)
        control_dt_s = cfg.integrator.control_dt_s
        self.action = action_params(self.action_cfg, cfg.servo, cfg.controllers.feedforward, control_dt_s)
        self._command = BoundKernel(commands_from_actions)
        self._command.bind(self.action)
        self.norm = normalisation
        if normalisation is not None:
            self.norm_mean = np.asarray(normalisation["mean"])
            self.norm_scale = np.sqrt(np.asarray(normalisation["var"]) + normalisation["epsilon"])
        self.servo_min_deg = cfg.servo.min_deg
        self.last_action = np.full(1, -1.0)
        self.last_correction_deg = np.zeros(1)  # the residual filter's memory (envs.schedule)
        self.asked_deg = np.full(1, np.nan)  # the last command asked for
        self.base_deg = np.full(1, np.nan)  # the schedule under it (NaN: the schedule alone)

    @classmethod
    def load(cls, bundle_dir: str | Path, cfg: ProjectConfig, name: str | None = None) -> PolicyController:
        """Load a bundle for use under `cfg` (no pickle, no torch); refuse one whose
        observation differs from what `cfg`'s environment provides (names, order, sensing)."""
        bundle = load_bundle(bundle_dir)
        check_observation(bundle.info, cfg.env.observation, str(bundle_dir))
        check_phase_estimate(bundle.info, cfg.controllers.phase_estimate, str(bundle_dir))
        return cls(
            bundle.actor,
            bundle.info,
            bundle.normalisation,
            cfg,
            name or f"policy:{bundle_dir}",
        )

    @classmethod
    def from_model(
        cls, model: BaseAlgorithm, vecnormalize: VecNormalize | None, cfg: ProjectConfig, algorithm: str
    ) -> PolicyController:
        """The in-memory policy (during training) as a controller, weights and statistics
        frozen now; the same numpy actor a bundle of it would load."""
        return cls(
            actor_of(model.policy, algorithm),
            bundle_info(cfg, algorithm, model.policy),
            normalisation_of(vecnormalize),
            cfg,
        )

    @property
    def observation_names(self) -> list[str]:
        return list(self.builder.names)

    @property
    def last_observation(self) -> np.ndarray | None:
        """The raw (unnormalised) observations behind the last `act`."""
        return self.builder.out

    def reset(self, n_envs: int) -> None:
        """New episodes: observation builder (phase, velocity, history) and last action."""
        self.builder.reset(n_envs)
        self.last_action = np.full(n_envs, -1.0)  # the environment starts at minimum damping
        self.last_correction_deg = np.zeros(n_envs)
        self.asked_deg = np.full(n_envs, np.nan)
        self.base_deg = np.full(n_envs, np.nan)

    def normalise(self, obs: np.ndarray) -> np.ndarray:
        """VecNormalize's observation transform with the saved statistics."""
        if self.norm is None:
            return obs
        clip = self.norm["clip_obs"]
        return np.clip((obs - self.norm_mean) / self.norm_scale, -clip, clip).astype(np.float32)

    def act_on_observation(self, obs: np.ndarray) -> np.ndarray:
        """Actions in [-1, 1] (n, 1) for raw observations (n, d), deterministic."""
        return np.clip(self.actor(self.normalise(obs)), -1.0, 1.0)

    def act(self, reading: ControllerInput) -> np.ndarray:
        """Observe as the environment does, act, and command the servo as the environment does."""
        obs = self.builder.build(
            reading.time_s,
            reading.force_rear_N,
            reading.force_fore_N,
            np.radians(reading.theta_deg),
            np.radians(reading.theta_dot_deg_s),
            self.last_action,
        )
        action = np.asarray(self.act_on_observation(obs)[:, 0], dtype=float)
        self.last_action = action
        last_command = np.ascontiguousarray(reading.last_command_deg, dtype=float)
        phase = self.builder.phase_pct
        if self.action.filter_residual:
            # where the servo was sent other than asked (the deployer's safety layer: the safe
            # setting, its rate limit), the filter goes on from the correction really applied,
            # as a command filter goes on from the command sent
            overridden = last_command != self.asked_deg
            applied = np.where(np.isnan(self.base_deg), 0.0, last_command - self.base_deg)
            self.last_correction_deg = np.where(overridden, applied, self.last_correction_deg)
        authority = authorities(self.builder.state, self.action)
        command, self.last_correction_deg = self._command(
            action, phase, last_command, self.last_correction_deg, authority
        )
        if self.action.filter_residual:
            self.asked_deg = command
            alone = phase >= self.action.schedule_alone_from_pct
            self.base_deg = np.where(alone, np.nan, command - self.last_correction_deg)
        return command


def _names(names: list[str], shown: int = 6) -> str:
    """A short list of observation names for a one-line message."""
    more = f" (+{len(names) - shown} more)" if len(names) > shown else ""
    return ", ".join(names[:shown]) + more


def check_observation(info: dict, provided: ObservationConfig, source: str) -> None:
    """One-line error when the bundle's observation is not what the environment provides."""
    wanted = info["observation"]["names"]
    have = observation_names(provided)
    if wanted != have:
        missing = [name for name in wanted if name not in have]
        extra = [name for name in have if name not in wanted]
        differs = "orders them otherwise"
        if missing or extra:
            differs = f"lacks {_names(missing)}" if missing else f"adds {_names(extra)}"
        raise ConfigError(
            f"policy:{source}: the policy observes {len(wanted)} terms and the environment {differs}; "
            "set env.observation as in the bundle's config.yaml"
        )
    trained = info["observation"]["config"]
    for key in ("force_sensing",):  # the heel-strike threshold is the phase estimator's
        if trained.get(key) != getattr(provided, key):
            raise ConfigError(
                f"policy:{source}: env.observation.{key}={getattr(provided, key)!r} but the "
                f"policy was trained with {short_repr(trained.get(key))}"
            )
    # the encoder model is not in the names (bundles from before it: the exact default)
    encoder = ObservationConfig(**trained).encoder
    if encoder != provided.encoder:
        raise ConfigError(
            f"policy:{source}: env.observation.encoder={short_repr(provided.encoder.model_dump())} but the "
            f"policy was trained with {short_repr(encoder.model_dump())}"
        )


# bundles from before the estimator was recorded: the heel strike timed at the step that read it
PHASE_ESTIMATE_BEFORE_RECORDED = {"strike_timing": "step"}


def check_phase_estimate(info: dict, provided: PhaseEstimateConfig, source: str) -> None:
    """One-line error when the bundle's sensed phase was estimated otherwise than the project
    estimates it (the policy would see another phase, and its residual another base)."""
    trained = info.get("phase_estimate", PHASE_ESTIMATE_BEFORE_RECORDED)
    for key, value in trained.items():
        if getattr(provided, key, None) != value:
            raise ConfigError(
                f"policy:{source}: controllers.phase_estimate.{key}={getattr(provided, key, None)!r} "
                f"but the policy was trained with {short_repr(value)}; set it as in the bundle"
            )


def inference_microseconds(
    controller: PolicyController, repeat: int = 7, number: int = 2000
) -> dict[str, float]:
    """Single-frame cost of a policy on this host (for `ankle bench deploy`): the numpy actor
    alone, and a whole `act` (observation, normalisation, actor, servo mapping); best of
    `repeat` means over `number` calls."""
    d = len(controller.info["observation"]["names"])
    obs = np.zeros((1, d), dtype=np.float32)
    one = np.zeros(1)
    reading = ControllerInput(one, one * np.nan, one, one, one, one, one + controller.servo_min_deg)
    controller.reset(1)
    return {
        "actor_us": microseconds_per_call(lambda: controller.actor(obs), repeat, number),
        "act_us": microseconds_per_call(lambda: controller.act(reading), repeat, number),
    }
