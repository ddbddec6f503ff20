"""The configuration of `ankle sweep` (`configs/sweeps/*.yaml`): the search space, the objective,
the sampler, the pruner and the heartbeat, and how one trial's parameters become an ordinary
training configuration.

A space key is a dotted configuration path. A key whose first part is a training field
(`hyperparameters.learning_rate`, `seed`, `policy_kwargs.net_arch`, ...) sets the training
configuration; any other key (`env.reward.effort_weight_per_deg`, `env.observation.terms`, ...)
becomes a `--set` line on the project configuration the run trains under. Every value a
dimension can take is checked against both before the first trial runs.
"""

from __future__ import annotations

import itertools
import json
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, model_validator

from agents.train_config import TrainConfig, load_train_config
from configs import find_config
from configs.loader import load_model
from configs.schema import ConfigError, ConfigReference, StrictModel, short_repr

Primitive = bool | int | float | str | None
DIRECTIONS = {"rmse_10_55_deg": "minimize", "gap_closed": "maximize"}


def _is_primitive(value: Any) -> bool:
    return value is None or isinstance(value, bool | int | float | str)


class ParamSpec(StrictModel):
    """One dimension: a float or integer `range` (optionally log-spaced or stepped), a list of
    `choices` for the sampler, or a `grid` that every trial cycles through (seeds)."""

    range: tuple[float, float] | None = None
    integer: bool = False
    log: bool = False
    step: float | None = Field(None, gt=0.0)
    choices: list[Any] | None = None
    grid: list[Any] | None = None

    @model_validator(mode="after")
    def _one_kind(self) -> ParamSpec:
        kinds = [k for k in ("range", "choices", "grid") if getattr(self, k) is not None]
        if len(kinds) != 1:
            raise ValueError(f"give exactly one of range, choices, grid (got {kinds or 'none'})")
        values = self.choices if self.choices is not None else self.grid
        if values is not None:
            labels = self.labels()
            if not labels or len(set(map(json.dumps, labels))) != len(labels):
                raise ValueError(f"{kinds[0]} {short_repr(values)}: must be non-empty without repeats")
            if self.log or self.step is not None or self.integer:
                raise ValueError("log, step and integer apply to a range only")
            return self
        low, high = self.range  # type: ignore[misc]
        if not low < high:
            raise ValueError(f"range [{low:g}, {high:g}]: low must be below high")
        if self.log and low <= 0.0:
            raise ValueError(f"range [{low:g}, {high:g}]: a log range must be positive")
        if self.log and self.step is not None:
            raise ValueError("a range is either log-spaced or stepped, not both")
        if self.integer and not (low.is_integer() and high.is_integer()):
            raise ValueError(f"range [{low:g}, {high:g}]: an integer range needs integer bounds")
        return self

    def values(self) -> list[Any]:
        """The values the dimension can take as written (a range: its two bounds)."""
        if self.range is not None:
            return [self._number(v) for v in self.range]
        return list(self.choices if self.choices is not None else self.grid)  # type: ignore[arg-type]

    def labels(self) -> list[Primitive]:
        """What Optuna stores: the values themselves, or their JSON text when any is a list or
        mapping (Optuna's categorical choices must be primitives)."""
        values = self.values()
        return values if all(_is_primitive(v) for v in values) else [json.dumps(v) for v in values]

    def decode(self, label: Any) -> Any:
        """The configuration value of a stored label."""
        return self.values()[self.labels().index(label)] if self.range is None else self._number(label)

    def _number(self, value: float) -> float | int:
        return int(value) if self.integer else float(value)

    def suggest(self, trial: Any, name: str) -> Any:
        """The trial's value: sampled, or fixed (an enqueued grid cell or a retried trial)."""
        if self.range is None:
            return self.decode(trial.suggest_categorical(name, self.labels()))
        low, high = self.values()
        if self.integer:
            return trial.suggest_int(name, low, high, step=int(self.step or 1), log=self.log)
        return trial.suggest_float(name, low, high, step=self.step, log=self.log)


class ObjectiveConfig(StrictModel):
    """What a trial is judged by: the periodic evaluation's metric on a scenario set, reduced
    over the run's evaluations (`best`, the evaluation whose bundle `best/` holds, or `last`).
    gap_closed is the share of the `feedforward:sensed` schedule's gap to the oracle that the
    policy closes, 1 - (policy - oracle) / (baseline - oracle), as `ankle compare` reports it."""

    metric: Literal["rmse_10_55_deg", "gap_closed"] = "rmse_10_55_deg"
    scenario: ConfigReference = "randomised"
    seeds: int | None = Field(8, ge=1)
    reduce: Literal["best", "last"] = "best"

    @property
    def direction(self) -> str:
        return DIRECTIONS[self.metric]


class SamplerConfig(StrictModel):
    """Optuna's sampler for the `range` and `choices` dimensions. A fixed seed repeats a
    one-worker sweep; with several workers leave it unset (equal seeds draw equal trials)."""

    kind: Literal["tpe", "random"] = "tpe"
    startup_trials: int = Field(5, ge=0)  # TPE: random trials before the model takes over
    seed: int | None = Field(None, ge=0)


class PrunerConfig(StrictModel):
    """Optuna's median pruner: a trial whose evaluation is worse than the median of earlier
    trials' at the same step stops, once `startup_trials` trials have finished and past the
    trial's first `warmup_evaluations` (the first is of the untrained policy)."""

    kind: Literal["median", "none"] = "median"
    startup_trials: int = Field(3, ge=0)
    warmup_evaluations: int = Field(1, ge=0)


class HeartbeatConfig(StrictModel):
    """A running trial's worker records a heartbeat every `interval_s`; a trial silent for
    `grace_s` is marked failed (its worker died) and queued again, at most `max_retry` times,
    resuming from its run directory's checkpoint where that worker's disk has it."""

    interval_s: int = Field(10, ge=1)
    grace_s: int = Field(60, ge=2)
    max_retry: int = Field(3, ge=0)

    @model_validator(mode="after")
    def _grace_exceeds_interval(self) -> HeartbeatConfig:
        if self.grace_s <= self.interval_s:
            raise ValueError(f"grace_s={self.grace_s} must exceed interval_s={self.interval_s}")
        return self


class SweepConfig(StrictModel):
    """A study: the training run every trial starts from, the space, the number of trials."""

    description: str = ""
    train: ConfigReference = "demo"  # a shipped training config's name or a YAML path
    overrides: list[str] = []  # `--set` lines on the training configuration of every trial
    trials: int | None = Field(None, ge=1)  # default: the grid's size (needed with a sampled space)
    objective: ObjectiveConfig = ObjectiveConfig()
    sampler: SamplerConfig = SamplerConfig()
    pruner: PrunerConfig = PrunerConfig()
    heartbeat: HeartbeatConfig = HeartbeatConfig()
    space: dict[str, ParamSpec] = {}

    @model_validator(mode="after")
    def _trials_known(self) -> SweepConfig:
        if self.trials is None and self.sampled_keys():
            raise ValueError("trials: needed when the space has range or choices dimensions")
        return self

    def grid_keys(self) -> list[str]:
        return [k for k, p in self.space.items() if p.grid is not None]

    def sampled_keys(self) -> list[str]:
        return [k for k, p in self.space.items() if p.grid is None]

    def grid_cells(self) -> list[dict[str, Primitive]]:
        """Every combination of the grid dimensions (as stored labels), in YAML order."""
        keys = self.grid_keys()
        return [dict(zip(keys, c)) for c in itertools.product(*(self.space[k].labels() for k in keys))]

    def n_trials(self, given: int | None) -> int:
        return given or self.trials or len(self.grid_cells())


def load_sweep_config(given: str | Path) -> tuple[Path, SweepConfig]:
    """The sweep YAML a user names (a path, or a shipped name in configs/sweeps/)."""
    path = find_config(given, "sweeps")
    return path, load_model(path, None, SweepConfig)


def train_base_path(sweep: SweepConfig) -> Path:
    return find_config(sweep.train, "train", option="train")


def is_train_key(key: str) -> bool:
    return key.split(".", 1)[0] in TrainConfig.model_fields


def _line(key: str, value: Any) -> str:
    return f"{key}={json.dumps(value)}"  # JSON is YAML: the override parser reads it back exactly


def trial_train_config(base: Path, sweep: SweepConfig, params: dict[str, Any]) -> TrainConfig:
    """The training configuration of one trial: the base file, the sweep's overrides, the
    objective's evaluation set and the trial's values (project keys as `--set` lines)."""
    lines = [*sweep.overrides, _line("eval.scenario", sweep.objective.scenario)]
    lines.append(_line("eval.seeds", sweep.objective.seeds))
    project = [_line(k, v) for k, v in params.items() if not is_train_key(k)]
    lines += [_line(k, v) for k, v in params.items() if is_train_key(k)]
    tcfg = load_train_config(base, lines)
    if project:
        tcfg = TrainConfig.model_validate({**tcfg.model_dump(), "overrides": [*tcfg.overrides, *project]})
    return tcfg


def check_space(source: Path, sweep: SweepConfig) -> None:
    """Every value of every dimension, alone on the base configuration, must make a valid
    training and project configuration; the first that does not is one ConfigError line."""
    from agents.training import project_config

    base = train_base_path(sweep)
    try:
        project_config(trial_train_config(base, sweep, {}))
    except ConfigError as exc:
        raise ConfigError(f"{source}: the base run ({base}) is not valid: {exc}") from None
    for key, spec in sweep.space.items():
        for value in spec.values():
            try:
                project_config(trial_train_config(base, sweep, {key: value}))
            except ConfigError as exc:
                kind = "training" if is_train_key(key) else "project configuration"
                raise ConfigError(
                    f"{source}: space.{key}={short_repr(value)} is not a valid {kind} value: {exc}"
                ) from None
