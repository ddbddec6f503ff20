"""Typed configuration of `ankle train` (`configs/train/*.yaml`), hyperparameters checked
against the chosen Stable-Baselines3 algorithm before anything is built."""

from __future__ import annotations

import inspect
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, model_validator

from agents.project_config import OracleConfig, load_config
from configs import packaged
from configs.schema import ConfigError, ConfigReference, RelPath, StrictModel, short_repr

# Constructor arguments the trainer sets itself (not hyperparameters).
MANAGED_ARGUMENTS = {"self", "policy", "env", "tensorboard_log", "policy_kwargs", "verbose", "seed",
                     "device", "_init_setup_model"}
# Ranges of the common hyperparameters: (low, high, low inclusive).
RANGES = {
    "learning_rate": (0.0, 1.0, False), "gamma": (0.0, 1.0, False), "gae_lambda": (0.0, 1.0, True),
    "n_steps": (1, 1e9, True), "batch_size": (1, 1e9, True), "n_epochs": (1, 1e6, True),
    "clip_range": (0.0, 10.0, False), "ent_coef": (0.0, 10.0, True), "vf_coef": (0.0, 100.0, True),
    "max_grad_norm": (0.0, 1e6, False), "buffer_size": (1, 1e9, True), "tau": (0.0, 1.0, False),
    "learning_starts": (0, 1e9, True), "gradient_steps": (-1, 1e6, True),
}


class EvalConfig(StrictModel):
    """Periodic evaluation against the feedforward schedule on a fixed scenario set."""

    scenario: ConfigReference = "randomised"  # a shipped set's name or a YAML path
    seeds: int | None = Field(8, ge=1)  # the set's first seeds (None: all)
    every_steps: int = Field(200_000, ge=1)
    baseline: str = "feedforward:sensed"  # the prototype's phase source
    # more sets to watch at every evaluation (all their seeds), logged beside the evaluation
    # but never choosing `best/`: e.g. the paper's operating point, `validation-nominal`
    watch: list[ConfigReference] = []


class ExtraSubjects(StrictModel):
    """More cloning subjects drawn from another scenario set's conditions (its randomisation),
    e.g. the paper's operating point, which the training distribution meets only rarely."""

    conditions: str = Field(min_length=1)  # a scenario set's name: its randomisation is used
    subjects: int = Field(ge=1, le=100_000)
    seeds_start: int = Field(ge=0)


class MixedConditions(StrictModel):
    """A scenario set's conditions mixed into the training distribution: an episode draws its
    subject from them with `probability` (env.randomisation_mixture)."""

    conditions: str = Field(min_length=1)  # a scenario set's name: its randomisation is used
    probability: float = Field(gt=0.0, lt=1.0)


class PretrainConfig(StrictModel):
    """Behaviour cloning of the oracle before RL (agents/pretrain.py): the dataset's subjects
    (the training distribution, on seeds of no scenario set), the oracle's budget for them,
    where its plans are cached, and the fit."""

    subjects: int = Field(64, ge=1, le=100_000)
    strides: int = Field(2, ge=1, le=100)
    seeds_start: int = Field(500_000, ge=0)
    # the plans cloned: greedy stride by stride (no lookahead), as every headline so far cloned
    oracle: OracleConfig = OracleConfig(generations=40, population_per_knot=4, restarts=1, polish=False,
                                        lookahead_passes=0)
    jobs: int = Field(2, ge=1, le=256)  # processes planning the oracle's strides
    cache_dir: RelPath = Path("runs/pretrain-cache")
    epochs: int = Field(100, ge=1, le=100_000)
    learning_rate: float = Field(1e-3, gt=0.0, le=1.0)
    batch_size: int = Field(512, ge=1)
    # the fit's loss: `mse` clones the mean of the oracle's corrections at similar states,
    # `l1` their median (a correction that only some subjects need is not applied to all)
    loss: Literal["mse", "l1"] = "mse"
    validation_fraction: float = Field(0.1, ge=0.0, lt=1.0)
    dagger_iterations: int = Field(0, ge=0, le=20)  # rounds of relabelling the clone's own states
    extra_subjects: list[ExtraSubjects] = []
    # the dataset's subjects walk their mean stride (stride_variability 0): the oracle foresees
    # each stride's deviations, which no policy can, so cloning its answers to them teaches
    # their average; on mean strides a plan depends on the subject alone
    mean_strides: bool = False
    # where the command filter would need a request past the servo's travel (the env clamps it
    # to the end, before the filter), ask for the end itself: the smallest action that gives the
    # same command. Off, the request is asked for, clipped only into the action range; both are
    # counted (`saturated_targets`). Off validates better (docs/headline_summary.md)
    targets_within_travel: bool = False


class TrainConfig(StrictModel):
    """One training run: which project configuration, which algorithm, how long, how often."""

    # Paths in a training YAML resolve against that YAML's directory (configs.schema.RelPath).
    project_config: RelPath = packaged("paper.yaml")
    overrides: list[str] = []  # `--set` lines applied to the project configuration
    training_scenario: ConfigReference | None = "randomised"  # its ranges become env.randomisation
    training_mixture: list[MixedConditions] = []  # other sets' conditions, each with its share
    algorithm: Literal["ppo", "sac", "td3"] = "ppo"
    total_timesteps: int = Field(1_000_000, ge=1)
    n_envs: int = Field(64, ge=1)
    vectorization: Literal["batched", "dummy"] = "batched"
    seed: int = Field(0, ge=0)
    normalize_observations: bool = True
    normalize_rewards: bool = True
    checkpoint_every_steps: int = Field(100_000, ge=1)
    eval: EvalConfig = EvalConfig()
    torch_threads: int = Field(1, ge=1)
    hyperparameters: dict[str, Any] = {}
    policy_kwargs: dict[str, Any] = {}
    pretrain: PretrainConfig | None = None  # behaviour cloning of the oracle first (fresh runs)
    # PPO: the actor is held fixed for the first steps while the critic learns its values
    # (agents/callbacks.CriticWarmupCallback), so a cloned actor is not moved by the
    # advantages of an untrained critic
    critic_warmup_steps: int = Field(0, ge=0)

    @model_validator(mode="after")
    def _hyperparameters_fit_the_algorithm(self) -> TrainConfig:
        check_hyperparameters(self.algorithm, self.hyperparameters)
        if self.critic_warmup_steps and self.algorithm != "ppo":
            raise ValueError(
                f"critic_warmup_steps={self.critic_warmup_steps}: only for algorithm ppo "
                f"(got {self.algorithm!r}); use 0"
            )
        return self


def algorithm_class(name: str) -> type:
    import stable_baselines3 as sb3

    return {"ppo": sb3.PPO, "sac": sb3.SAC, "td3": sb3.TD3}[name]


def hyperparameter(tcfg: TrainConfig, name: str) -> Any:
    """A hyperparameter as the algorithm will use it: the configured value or SB3's default."""
    if name in tcfg.hyperparameters:
        return tcfg.hyperparameters[name]
    return inspect.signature(algorithm_class(tcfg.algorithm).__init__).parameters[name].default


def steps_per_rollout(tcfg: TrainConfig) -> tuple[int, str]:
    """Environment steps SB3 collects between two checks of the step budget, and why: `learn`
    always finishes a rollout, so a run ends on a multiple of this past its start."""
    if tcfg.algorithm == "ppo":
        n_steps = int(hyperparameter(tcfg, "n_steps"))
        return n_steps * tcfg.n_envs, f"a PPO rollout is n_steps {n_steps} x {tcfg.n_envs} envs"
    freq = hyperparameter(tcfg, "train_freq")
    count, unit = (freq, "step") if isinstance(freq, int) else (int(freq[0]), str(freq[1]))
    if unit != "step":  # episodes end at different steps: at least one step of every env
        return tcfg.n_envs, f"one step of {tcfg.n_envs} envs"
    return count * tcfg.n_envs, f"train_freq {count} x {tcfg.n_envs} envs"


def planned_steps(tcfg: TrainConfig, start: int) -> int:
    """The step count a run from `start` to `total_timesteps` will end at."""
    per, _ = steps_per_rollout(tcfg)
    remaining = max(tcfg.total_timesteps - start, 0)
    return start + -(-remaining // per) * per


def check_hyperparameters(algorithm: str, hyperparameters: dict[str, Any]) -> None:
    """Unknown names, wrong types and out-of-range values, each named with what is allowed."""
    params = inspect.signature(algorithm_class(algorithm).__init__).parameters
    allowed = sorted(set(params) - MANAGED_ARGUMENTS)
    for key, value in hyperparameters.items():
        if key not in allowed:
            raise ValueError(
                f"hyperparameters.{key}: not a {algorithm.upper()} hyperparameter; allowed: "
                + ", ".join(allowed)
            )
        default = params[key].default
        numeric = isinstance(default, int | float) and not isinstance(default, bool)
        if numeric and (isinstance(value, bool) or not isinstance(value, int | float)):
            raise ValueError(f"hyperparameters.{key}={short_repr(value)}: must be a number")
        if key in RANGES and isinstance(value, int | float):
            lo, hi, inclusive = RANGES[key]
            if not ((lo <= value if inclusive else lo < value) and value <= hi):
                bracket = "[" if inclusive else "("
                raise ValueError(
                    f"hyperparameters.{key}={short_repr(value)}: must lie in {bracket}{lo:g}, {hi:g}]"
                )


def load_train_config(path: Path | None, overrides: list[str] | None = None) -> TrainConfig:
    """The training YAML, validated, with its scenario sets looked up (an unknown name is
    refused here, before a run says it starts)."""
    from agents.scenario_runs import load_scenario, refuse_reporting_only

    try:
        tcfg = load_config(path, overrides, model=TrainConfig)
    except ConfigError:
        raise
    except ValueError as exc:
        raise ConfigError(f"{path}: {exc}") from None
    shaping = {"training_scenario": tcfg.training_scenario, "eval.scenario": tcfg.eval.scenario}
    for field, scenario in shaping.items():  # these choose what is learnt and which bundle is kept
        refuse_reporting_only(scenario, field)
    named = shaping | {f"eval.watch[{i}]": watched for i, watched in enumerate(tcfg.eval.watch)}
    for field, scenario in named.items():
        if scenario is not None:
            try:
                load_scenario(scenario)
            except ConfigError as exc:
                raise ConfigError(f"{field}: {exc}") from None
    return tcfg
