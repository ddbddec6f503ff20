"""What `gym.make("SemiActiveAnkle-v0", config=..., overrides=[...], scenario=...)` means.

`config`: a project YAML (a path, or the name of a shipped one such as "paper"), a dict of the
same sections, or None for the defaults; `overrides`: `key.path=value` lines as `--set` takes
them; `scenario`: a scenario set (shipped name such as "randomised", or a YAML path) whose
ranges become `env.randomisation` and whose gait dataset, if it names one, is walked. The
environment uses the sections the simulator needs (ankle, damper, servo, integrator, gait,
env) and `controllers.feedforward` / `controllers.phase_estimate` (the residual action's base
schedule and the sensed phase); `seed`, the other controllers and `sensing` belong to the
`ankle` commands and are not read here. Bad values raise ConfigError with one line, as on the
command line.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, NamedTuple

from pydantic import model_validator

from configs.loader import load_model
from configs.schema import ConfigError, StrictModel
from envs.env_config import DynamicsConfig, EnvConfig, FeedforwardConfig, PhaseEstimateConfig
from sensing.sensing_config import StanceConfig


class EnvControllers(StrictModel):
    """The controllers section as the environment reads it (the others pass unread)."""

    feedforward: FeedforwardConfig = FeedforwardConfig()
    phase_estimate: PhaseEstimateConfig = PhaseEstimateConfig()
    rule_based: dict[str, Any] = {}
    mode_aware: dict[str, Any] = {}
    oracle: dict[str, Any] = {}


class EnvFileConfig(DynamicsConfig):
    """A project YAML as the environment reads it (the command-line sections pass unread, but
    for sensing.stance.contact_N, from which the sensed phase's heel-strike threshold derives)."""

    env: EnvConfig = EnvConfig()
    seed: int | None = None
    controllers: EnvControllers = EnvControllers()
    sensing: dict[str, Any] = {}

    @model_validator(mode="after")
    def _one_foot_loaded_setting(self) -> EnvFileConfig:
        stance = self.sensing.get("stance", {})
        given = stance.get("contact_N") if isinstance(stance, dict) else None
        contact = StanceConfig() if given is None else StanceConfig(contact_N=given)
        self.controllers.phase_estimate.follow_contact(contact.contact_N)
        return self


class EnvSetup(NamedTuple):
    """What an environment is built from (None: the defaults)."""

    dynamics: DynamicsConfig | None
    env: EnvConfig | None
    feedforward: FeedforwardConfig | None
    phase: PhaseEstimateConfig | None


def env_configs(
    config: str | Path | dict | None = None,
    overrides: list[str] | None = None,
    scenario: str | Path | None = None,
    dynamics: DynamicsConfig | None = None,
    env: EnvConfig | None = None,
    feedforward: FeedforwardConfig | None = None,
    phase: PhaseEstimateConfig | None = None,
) -> EnvSetup:
    """The simulator, environment, schedule and phase configurations from either the typed
    objects (`dynamics=`, `env=`, ...: the library's own callers) or a config file, dict,
    overrides and scenario (a researcher's `gym.make`)."""
    if config is None and not overrides and scenario is None:
        return EnvSetup(dynamics, env, feedforward, phase)
    if any(v is not None for v in (dynamics, env, feedforward, phase)):
        raise ConfigError("SemiActiveAnkle: give config=/overrides=/scenario= or the typed configs, not both")
    if isinstance(overrides, str) or not all(isinstance(o, str) for o in overrides or []):
        raise ConfigError("overrides: a list of 'key.path=value' strings, e.g. ['gait.body_mass_kg=80']")
    if config is not None and not isinstance(config, str | Path | dict):
        raise ConfigError(f"config: a YAML path, a shipped name or a dict, not {type(config).__name__}")
    file = load_model(config, overrides, EnvFileConfig, option="config")
    dynamics: DynamicsConfig = file  # the file's simulator sections (EnvFileConfig is a DynamicsConfig)
    env = file.env
    if scenario is not None:
        from envs.scenario_sets import load_scenario

        chosen = load_scenario(scenario)
        env = env.model_copy(update={"randomisation": chosen.randomisation, "walk": chosen.walk_config})
        dynamics = dynamics.model_copy(update={"gait": chosen.gait_config(dynamics.gait)})
    return EnvSetup(dynamics, env, file.controllers.feedforward, file.controllers.phase_estimate)
