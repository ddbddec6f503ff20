"""The project's configuration: YAML files in `configs/` validated into typed objects.

`load_config(path, overrides)` reads a YAML file, applies `key.path=value` overrides (values
parsed as YAML, so `--set ankle.end_stops.enabled=false` gives a bool) and validates the
result. Any problem raises ConfigError with one line naming the key, the value and what is
allowed; the command line turns it into exit code 2.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, Field, ValidationError, field_validator

from configs import find_config
from configs.schema import ConfigError, StrictModel, safe_load_yaml, short_repr
from envs.config import DynamicsConfig, EnvConfig
from sensing.config import FootSensingConfig, ForceModelRecipe, StanceConfig
from sensing.stance import Stance

STANCE_LABELS = tuple(s.label for s in Stance)


class FeedforwardPoint(StrictModel):
    """From `gait_pct` on (until the next point), the schedule asks for `damper_deg`."""

    gait_pct: float = Field(ge=0.0, lt=100.0)
    damper_deg: float = Field(ge=0.0, le=270.0)


class FeedforwardConfig(StrictModel):
    """The paper's feedforward damping schedule: adjustment points over the gait cycle."""

    points: list[FeedforwardPoint] = [
        FeedforwardPoint(gait_pct=0.0, damper_deg=0.0),
        FeedforwardPoint(gait_pct=8.0, damper_deg=200.0),
        FeedforwardPoint(gait_pct=25.0, damper_deg=230.0),
        FeedforwardPoint(gait_pct=55.0, damper_deg=0.0),
    ]

    @field_validator("points")
    @classmethod
    def _increasing(cls, points: list[FeedforwardPoint]) -> list[FeedforwardPoint]:
        pct = [p.gait_pct for p in points]
        if not points or any(b <= a for a, b in zip(pct, pct[1:])):
            raise ValueError(f"gait_pct values {pct} must be non-empty and increase")
        return points


class PhaseEstimateConfig(StrictModel):
    """Gait phase from the sensed forces, as the prototype must: a heel strike is the total
    force rising past `heel_strike_N`; the stride time is the mean of the last strides."""

    heel_strike_N: float = Field(50.0, gt=0.0)
    initial_stride_time_s: float = Field(1.1, gt=0.2, le=5.0)  # before two strikes are seen
    strides_averaged: int = Field(3, ge=1)
    min_stride_time_s: float = Field(0.4, gt=0.0)  # shorter intervals are bounces, ignored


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
        bad = {k: v for k, v in mapping.items() if not 0.0 <= v <= 270.0}
        if bad:
            raise ValueError(f"settings {bad} outside the valve's 0..270 deg")
        return mapping


class OracleConfig(StrictModel):
    """The oracle's optimiser: knots of the servo command over each stride, differential
    evolution with restarts (their agreement is reported)."""

    knot_spacing_pct: float = Field(5.0, gt=0.5, le=50.0)
    last_knot_pct: float = Field(70.0, gt=0.0, le=100.0)  # the command holds after it
    population_per_knot: int = Field(6, ge=2)
    generations: int = Field(150, ge=1)
    restarts: int = Field(2, ge=1)
    polish: bool = True  # refine the best candidate with L-BFGS-B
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


class ControllersConfig(StrictModel):
    feedforward: FeedforwardConfig = FeedforwardConfig()
    phase_estimate: PhaseEstimateConfig = PhaseEstimateConfig()
    rule_based: RuleBasedConfig = RuleBasedConfig()
    oracle: OracleConfig = OracleConfig()


class SensingSection(StrictModel):
    """The plantar-force sensing stack: simulated hardware, force-model recipe, classifier."""

    foot: FootSensingConfig = FootSensingConfig()
    force_model: ForceModelRecipe = ForceModelRecipe()
    stance: StanceConfig = StanceConfig()
    sample_rate_hz: float = Field(100.0, gt=0.0)


class ProjectConfig(DynamicsConfig):
    """The root of every YAML file in `configs/`."""

    seed: int = Field(0, ge=0)
    controllers: ControllersConfig = ControllersConfig()
    sensing: SensingSection = SensingSection()
    env: EnvConfig = EnvConfig()

    def dynamics(self) -> DynamicsConfig:
        return DynamicsConfig(**{k: getattr(self, k) for k in DynamicsConfig.model_fields})


def _allowed_keys(model: type[BaseModel], loc: tuple) -> list[str]:
    """The field names allowed at the level where an unknown key `loc[-1]` appeared."""
    for part in loc[:-1]:
        field = model.model_fields.get(str(part))
        annotation = getattr(field, "annotation", None)
        if not (isinstance(annotation, type) and issubclass(annotation, BaseModel)):
            return []
        model = annotation
    return sorted(model.model_fields)


def format_validation_error(err: ValidationError, model: type[BaseModel], source: str) -> str:
    """One line: where, which key, which value (bounded), what is allowed."""
    first = err.errors()[0]
    loc = tuple(first["loc"])
    key = ".".join(str(p) for p in loc) or "(root)"
    if first["type"] == "extra_forbidden":
        allowed = ", ".join(_allowed_keys(model, loc))
        return f"{source}: unknown key '{key}'; allowed here: {allowed}"
    value = first.get("input")
    msg = first["msg"].removeprefix("Value error, ")
    if not loc:  # a check across fields: its message names them
        return f"{source}: {msg}"
    if first["type"] == "value_error" and isinstance(value, dict):  # a section's own check
        return f"{source}: {msg}" if msg.startswith(str(loc[0])) else f"{source}: {key}.{msg}"
    more = f" (and {len(err.errors()) - 1} more)" if len(err.errors()) > 1 else ""
    return f"{source}: {key}={short_repr(value)}: {msg}{more}"


def _annotation_at(model: type[BaseModel], dotted: str) -> Any:
    """The annotation of the field at a dotted key path (None if there is no such field)."""
    annotation: Any = model
    for part in dotted.split("."):
        fields = getattr(annotation, "model_fields", None)
        if not isinstance(annotation, type) or fields is None or part not in fields:
            return None
        annotation = fields[part].annotation
    return annotation


def _set_path(tree: dict, dotted: str, value: Any) -> None:
    parts = dotted.split(".")
    node = tree
    for part in parts[:-1]:
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            raise ConfigError(f"--set {dotted}: '{part}' is a value, not a section")
        node = child
    node[parts[-1]] = value


def parse_override(text: str) -> tuple[str, Any]:
    """`a.b.c=value` into ('a.b.c', parsed value)."""
    key, sep, raw = text.partition("=")
    if not sep or not key.strip():
        raise ConfigError(f"--set {short_repr(text)}: expected key.path=value")
    value = safe_load_yaml(raw, f"--set {key.strip()}") if raw.strip() else None
    return key.strip(), value


def load_tree(path: Path) -> dict:
    """The mapping in a YAML file, read safely (see `configs.schema.safe_load_yaml`)."""
    tree = safe_load_yaml(path.read_text(), str(path)) or {}
    if not isinstance(tree, dict):
        raise ConfigError(f"{path}: the top level must be a mapping of sections")
    return tree


def _is_path_field(model: type[BaseModel], dotted: str) -> bool:
    return "Path" in str(_annotation_at(model, dotted))


def load_config(
    path: Path | str | None, overrides: list[str] | None = None, model: type[BaseModel] = ProjectConfig,
    option: str = "--config",
) -> Any:
    """Validated configuration from a YAML file (found as `configs.find_config` says, or the
    defaults) plus `--set` overrides. Relative paths in the file resolve against its
    directory; those given with `--set`, against the working directory."""
    found = find_config(path, option=option) if path is not None else None
    tree = load_tree(found) if found is not None else {}
    for text in overrides or []:
        key, value = parse_override(text)
        if isinstance(value, str) and _is_path_field(model, key):
            value = str(Path(value).expanduser().absolute())
        _set_path(tree, key, value)
    source = str(path) if path is not None else "defaults"
    if overrides:
        source += " with --set"
    context = {"base_dir": found.resolve().parent if found is not None else None}
    try:
        return model.model_validate(tree, context=context)
    except ValidationError as err:
        raise ConfigError(format_validation_error(err, model, source)) from None


def dump_config(cfg: BaseModel, path: Path) -> None:
    """Write the fully resolved configuration; `--config` reads it back unchanged."""
    path.write_text(yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False))
