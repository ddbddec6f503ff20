"""Scenario sets: named lists of conditions and seeds that controllers are compared on.

A set lives in `configs/scenarios/NAME.yaml`: a description, the seeds, strides per seed and
the ranges subjects are drawn from (the environment's `randomisation` section). Seed s gives
exactly the first episode of the environment reset with seed s under those ranges, so a
policy evaluated in the environment and in `ankle compare` meets the same subjects.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pydantic import Field

from agents.config import ConfigError, ProjectConfig, load_config
from agents.controllers import Controller
from agents.rollout import Trajectory, run_strides
from configs import packaged, packaged_names
from configs.schema import StrictModel
from envs.config import RandomisationConfig
from envs.env_core import episode_generator, reset_episodes
from envs.force_sensing import make_force_sensing
from envs.simulator import AnkleBatch


class SeedRange(StrictModel):
    """Seeds start, start + 1, ..., start + count - 1."""

    start: int = Field(0, ge=0)
    count: int = Field(10, ge=1, le=100_000)


class ScenarioSet(StrictModel):
    """One scenario set's YAML: its seeds, strides per seed and subject ranges."""

    name: str = ""
    description: str = ""
    seeds: SeedRange = SeedRange()
    strides: int = Field(3, ge=1, le=1000)
    randomisation: RandomisationConfig = RandomisationConfig()

    @property
    def seed_list(self) -> list[int]:
        """The set's seeds in order."""
        return list(range(self.seeds.start, self.seeds.start + self.seeds.count))


def scenario_names() -> list[str]:
    """Names of the packaged scenario sets."""
    return packaged_names("scenarios")


def load_scenario(name_or_path: str) -> ScenarioSet:
    """A scenario set by name (shipped configs/scenarios/NAME.yaml) or by YAML path."""
    path = Path(name_or_path)
    if path.suffix not in (".yaml", ".yml"):
        if name_or_path not in scenario_names():
            raise ConfigError(
                f"unknown scenario set {name_or_path!r}; valid: {', '.join(scenario_names())} "
                "(or a path to a YAML file)"
            )
        path = packaged(f"scenarios/{name_or_path}.yaml")
    scenario = load_config(path, model=ScenarioSet, option="scenario set")
    scenario.name = scenario.name or path.stem
    return scenario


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
    dynamics = cfg.dynamics()
    sensing = make_force_sensing(cfg.env.observation, dynamics, cfg.sensing.foot, cfg.sensing.force_model)
    batch = AnkleBatch(dynamics, len(seeds), force_sensing=sensing)
    rngs = [episode_generator(s) for s in seeds]
    reset_episodes(batch, scenario.randomisation, rngs, np.arange(len(seeds)))
    return batch
