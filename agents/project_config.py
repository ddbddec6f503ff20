"""The project's configuration: YAML files in `configs/` validated into typed objects.

`load_config(path, overrides)` reads a YAML file, applies `key.path=value` overrides (values
parsed as YAML, so `--set ankle.end_stops.enabled=false` gives a bool) and validates the
result. Any problem raises ConfigError with one line naming the key, the value and what is
allowed; the command line turns it into exit code 2.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, Field, ValidationError, field_validator, model_validator

from configs import packaged
from configs.loader import format_validation_error, load_model, load_tree
from configs.schema import ConfigError, StrictModel
from envs.env_config import (  # the schedule and phase settings live with the env, which uses them
    VALVE_RANGE_DEG,
    DynamicsConfig,
    EnvConfig,
    FeedforwardConfig,
    PhaseEstimateConfig,
)
from sensing.sensing_config import (
    NAMED_RECIPES,
    FootSensingConfig,
    ForceModelRecipe,
    StanceConfig,
    TareConfig,
)
from sensing.stance import Stance

STANCE_LABELS = tuple(s.label for s in Stance)


class RuleBasedConfig(StrictModel):
    """Damper setting (valve deg, 0..270) for each label of the stance classifier."""

    damper_deg: dict[Literal[STANCE_LABELS], float] = {  # type: ignore[valid-type]
        "no-contact": 67.9,  # swing: low, ready for the next heel strike
        "heel-strike": 67.9,  # low at heel contact, as the schedule's first point
        "foot-flat": 195.1,  # raised for dorsiflexion control
        "dorsiflexion": 270.0,  # high for mid-stance stabilisation
        "toe-off": 114.6,  # reduced for unloading and reset
    }

    @field_validator("damper_deg")
    @classmethod
    def _complete(cls, mapping: dict[str, float]) -> dict[str, float]:
        missing = [label for label in STANCE_LABELS if label not in mapping]
        if missing:
            raise ValueError(f"missing labels {missing}; every one of {list(STANCE_LABELS)} needs a setting")
        bad = {k: v for k, v in mapping.items() if not 0.0 <= v <= VALVE_RANGE_DEG}
        if bad:
            raise ValueError(f"settings {bad} outside the valve's 0..{VALVE_RANGE_DEG:g} deg")
        return mapping


class OracleConfig(StrictModel):
    """The oracle's optimiser: knots of the servo command over each stride, differential
    evolution with restarts (their agreement is reported)."""

    knot_spacing_pct: float = Field(5.0, gt=0.5, le=50.0)
    last_knot_pct: float = Field(70.0, gt=0.0, le=100.0)  # after it: see `tail`
    # after the last knot the command holds it (the limit in `ankle compare`), or follows the
    # schedule (`feedforward:sensed`'s commands), as a residual policy's does where it adds
    # nothing: the plan a warm start clones, whose late swing is then the one a policy meets
    tail: Literal["hold", "schedule"] = "hold"
    # a tie-break: this many deg of RMSE per deg of mean distance from the schedule's command
    # over the stride, so that knots the 10-55 % window cannot feel settle at the schedule
    # instead of wherever the search left them (0: the oracle minimises the RMSE alone)
    schedule_weight: float = Field(0.0, ge=0.0, le=1.0)
    population_per_knot: int = Field(6, ge=2)
    generations: int = Field(150, ge=1)
    restarts: int = Field(2, ge=1)
    polish: bool = True  # refine the best candidate with L-BFGS-B
    # passes after the first that plan each stride for its own window and the next stride's,
    # the next driven by the previous pass's plan: what a stride leaves after its window (the
    # command at the next heel strike, the ankle's swing) then counts, which a greedy plan
    # leaves to chance (0: greedy, stride by stride)
    lookahead_passes: int = Field(1, ge=0, le=5)
    # baselines whose command sequences seed the search (and stand as candidates themselves),
    # so that the oracle is never worse than any of them
    seed_controllers: list[str] = [
        "feedforward", "feedforward:sensed", "rule-based", "fixed:0", "fixed:135", "fixed:270",
    ]

    @field_validator("seed_controllers")
    @classmethod
    def _baselines_only(cls, specs: list[str]) -> list[str]:
        for spec in specs:
            name, _, arg = spec.partition(":")
            ok = (name == "feedforward" and arg in ("", "clock", "sensed")) or (
                name == "rule-based" and not arg) or name == "fixed"
            if not ok:
                raise ValueError(
                    f"seed_controllers: {spec!r} is not a baseline; allowed: feedforward, "
                    "feedforward:sensed, rule-based, fixed:DEG"
                )
        return specs


# What the mode-aware controller reads of each closed stride (agents/mode_aware.py), in order.
MODE_FEATURES = (
    "stride_period_s", "stance_fraction", "fore_share_at_strike", "foot_flat_angle_change_deg",
    "foot_flat_fraction", "peak_fore_share",
)


class ModeClass(StrictModel):
    """One class the mode-aware controller tells apart: the walk it was calibrated on (a mode,
    and a speed for level walking), its schedule and its centroid in MODE_FEATURES."""

    mode: str
    speed_m_s: float | None = Field(None, gt=0.0, le=5.0)
    schedule: FeedforwardConfig
    centroid: list[float]

    @field_validator("centroid")
    @classmethod
    def _one_per_feature(cls, centroid: list[float]) -> list[float]:
        if len(centroid) != len(MODE_FEATURES):
            raise ValueError(f"{len(centroid)} values; one per feature of {list(MODE_FEATURES)}")
        return centroid


MODE_AWARE_YAML = "mode_aware.yaml"  # the shipped calibration: classes and feature scales


@functools.lru_cache(maxsize=1)
def shipped_mode_aware() -> dict[str, Any]:
    """configs/mode_aware.yaml's `controllers.mode_aware` section (`ankle calibrate --per-mode`)."""
    return load_tree(packaged(MODE_AWARE_YAML))["controllers"]["mode_aware"]


class ModeAwareConfig(StrictModel):
    """The `mode-aware` baseline, like a commercial hydraulic ankle: the mode of each stride
    from the sensors (nearest centroid in MODE_FEATURES, each divided by its scale), then that
    class's schedule on the sensed phase; standing (no heel strike for `standing_after_s`
    with the foot loaded) holds `standing_damper_deg`. The classes and scales default to the
    shipped calibration (configs/mode_aware.yaml, from `ankle calibrate --per-mode`)."""

    classes: dict[str, ModeClass] = Field(default_factory=lambda: {
        name: ModeClass.model_validate(c) for name, c in shipped_mode_aware()["classes"].items()
    })
    feature_scale: list[float] = Field(default_factory=lambda: list(shipped_mode_aware()["feature_scale"]))
    start: str = "level"  # the class before the first stride is classified
    standing_after_s: float = Field(2.0, gt=0.3, le=10.0)  # above the slowest stride (stairs up: 1.67 s)
    standing_damper_deg: float = Field(270.0, ge=0.0, le=VALVE_RANGE_DEG)

    @model_validator(mode="after")
    def _consistent(self) -> ModeAwareConfig:
        if not self.classes:
            return self
        if len(self.feature_scale) != len(MODE_FEATURES) or not all(v > 0 for v in self.feature_scale):
            raise ValueError(f"feature_scale: one value > 0 per feature of {list(MODE_FEATURES)}")
        if self.start not in self.classes:
            raise ValueError(f"start={self.start!r}: not a class; allowed: {', '.join(self.classes)}")
        return self


class ControllersConfig(StrictModel):
    """The `controllers:` section: settings of every baseline and of the oracle."""

    feedforward: FeedforwardConfig = FeedforwardConfig()
    phase_estimate: PhaseEstimateConfig = PhaseEstimateConfig()
    rule_based: RuleBasedConfig = RuleBasedConfig()
    mode_aware: ModeAwareConfig = ModeAwareConfig()
    oracle: OracleConfig = OracleConfig()


class SensingSection(StrictModel):
    """The plantar-force sensing stack: simulated hardware, force-model recipe, classifier
    (whose `contact_N` is the one "foot loaded" setting), tare and re-zeroing."""

    foot: FootSensingConfig = FootSensingConfig()
    force_model: ForceModelRecipe = ForceModelRecipe()
    recipes: dict[str, ForceModelRecipe] = Field(default_factory=lambda: dict(NAMED_RECIPES))  # --recipe NAME
    stance: StanceConfig = StanceConfig()
    tare: TareConfig = TareConfig()
    sample_rate_hz: float = Field(100.0, gt=0.0)

    @field_validator("recipes", mode="before")
    @classmethod
    def _over_the_named_recipes(cls, value: Any) -> Any:
        """Settings given for a named recipe go over its own (`--set sensing.recipes.
        cross-session.epochs=400` changes that one setting and keeps the other names); a new
        name starts from the defaults."""
        if not isinstance(value, dict):
            return value
        merged: dict[str, Any] = {name: r.model_dump() for name, r in NAMED_RECIPES.items()}
        for name, given in value.items():
            merged[name] = {**merged.get(name, {}), **given} if isinstance(given, dict) else given
        return merged


class ProjectConfig(DynamicsConfig):
    """The root of every YAML file in `configs/`. Its simulator sections (ankle, damper,
    servo, integrator, gait) make it the DynamicsConfig the simulator takes: it is passed as
    it is, never rebuilt into a second object."""

    seed: int = Field(0, ge=0)
    controllers: ControllersConfig = ControllersConfig()
    sensing: SensingSection = SensingSection()
    env: EnvConfig = EnvConfig()

    @model_validator(mode="after")
    def _one_foot_loaded_setting(self) -> ProjectConfig:
        """`sensing.stance.contact_N` is the one "foot loaded" setting (`sensing.stance.
        foot_loaded` is the one test): the sensed phase's heel-strike threshold, which the
        environment's time-since-heel-strike clock reads too, is derived from it (written
        past validation, so it never counts as set); setting it apart is refused. Every
        later assignment, in any section, is checked across the whole configuration as a
        file would be, and the threshold follows contact_N (`watch_assignments`)."""
        self.controllers.phase_estimate.follow_contact(self.sensing.stance.contact_N)
        self.watch_assignments(self._check_across)
        return self

    def _check_across(self) -> None:
        """After an assignment: the configuration as a whole, as `load_config` checks a file
        (the derived threshold left out), then the threshold derived again."""
        derived = {"controllers": {"phase_estimate": {"heel_strike_N"}}}
        try:
            type(self).model_validate(self.model_dump(exclude=derived))
            self.controllers.phase_estimate.follow_contact(self.sensing.stance.contact_N)
        except ValidationError as err:
            raise ConfigError(format_validation_error(err, type(self), "assignment")) from None
        except ValueError as exc:
            raise ConfigError(str(exc)) from None


DEFAULT_PROJECT_YAML = "configs/paper.yaml"  # every command's --config default: the paper's setup


def load_config(
    path: Path | str | None, overrides: list[str] | None = None, model: type[BaseModel] = ProjectConfig,
    option: str = "--config", override_option: str = "--set",
) -> Any:
    """The project configuration (or another `model`) from a YAML file and `--set` overrides,
    as `configs.loader.load_model` reads every configuration."""
    return load_model(path, overrides, model, option, override_option)
