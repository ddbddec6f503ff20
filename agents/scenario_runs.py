"""Running controllers on scenario sets (the sets themselves: `envs/scenario_sets.py`, whose
names are re-exported here for the commands)."""

from __future__ import annotations

import numpy as np

from agents.controllers import Controller
from agents.project_config import ProjectConfig
from agents.rollout import Trajectory, run_strides
from configs.schema import ConfigError
from envs.env_config import RandomisationConfig
from envs.env_core import episode_generator, reset_episodes
from envs.force_sensing import make_force_sensing
from envs.scenario_sets import ScenarioSet as ScenarioSet
from envs.scenario_sets import load_scenario as load_scenario
from envs.scenario_sets import scenario_names as scenario_names
from envs.simulator import AnkleBatch

REPORTING_ONLY = ("held-out", "walks-held-out")  # sets that report results and must never shape training


def refuse_reporting_only(name: str | None, where: str) -> None:
    """A one-line ConfigError where a set for reporting only would shape training (what is
    learnt, or which bundle is kept); `where` names the field."""
    if name in REPORTING_ONLY:
        allowed = [n for n in scenario_names() if n not in REPORTING_ONLY]
        raise ConfigError(
            f"{where}={name!r}: a set for reporting only, never for training or choosing; "
            f"choose one of {allowed}"
        )


def scenario_conditions(name: str, where: str) -> RandomisationConfig:
    """The randomisation of the shipped scenario set `name` (for cloning subjects and training
    mixtures drawn from another set's conditions); `where` names the field in the error."""
    if name not in scenario_names():
        raise ConfigError(f"{where}={name!r}: not a scenario set; choose one of {scenario_names()}")
    refuse_reporting_only(name, where)
    return load_scenario(name).randomisation


def run_scenario(
    cfg: ProjectConfig, scenario: ScenarioSet, controller: Controller, seeds: list[int] | None = None
) -> list[Trajectory]:
    """A controller on the scenario's subjects (optionally a subset of its seeds), one
    trajectory per seed over the set's strides."""
    return run_strides(scenario_batch(cfg, scenario, seeds), controller, scenario.strides)


def scenario_batch(cfg: ProjectConfig, scenario: ScenarioSet, seeds: list[int] | None = None) -> AnkleBatch:
    """The simulator reset to the scenario's subjects and strides (optionally a subset of its
    seeds), sensing forces as the configuration says."""
    seeds = scenario.seed_list if seeds is None else seeds
    dynamics = cfg.model_copy(update={"gait": scenario.gait_config(cfg.gait)})
    sensing = make_force_sensing(
        cfg.env.observation, dynamics, cfg.sensing.foot, cfg.sensing.force_model,
        cfg.sensing.stance, cfg.sensing.tare,
    )
    batch = AnkleBatch(dynamics, len(seeds), force_sensing=sensing)
    rngs = [episode_generator(s) for s in seeds]
    reset_episodes(batch, scenario.randomisation, rngs, np.arange(len(seeds)), walk=scenario.walk_config)
    return batch
