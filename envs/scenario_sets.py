"""Scenario sets: named lists of seeds and subject ranges that controllers meet.

A set lives in `configs/scenarios/NAME.yaml` (shipped) or any YAML file: a description, the
seeds, strides per seed and the ranges subjects are drawn from (the environment's
`randomisation` section), optionally over a gait dataset (`gait.dataset`) and some of its
conditions (`gait.conditions`: each condition becomes its own set, `NAME:CONDITION`, with the
same seeds), or the conditions of some of its subjects (`gait.subjects`, `gait.exclude_subjects`:
a dataset imported from lab files records each condition's subject), reported one set per
subject with `split("subject")` (a leave-one-subject-out comparison evaluates each subject's set
against policies trained on a set that excludes that subject). Seed s gives exactly the first
episode of the environment reset with seed s under those ranges, so a policy evaluated in the
environment and in `ankle compare` meets the same subjects. The training environment
(`gym.make(..., scenario=NAME)`) and `ankle compare` read sets here.
"""

from __future__ import annotations

from pathlib import Path

from pydantic import Field, ValidationError, model_validator

from configs import packaged, packaged_names
from configs.loader import load_model
from configs.schema import ConfigError, RelPath, StrictModel
from envs.env_config import GaitConfig, RandomisationConfig, WalkChain, WalkConfig, WalkSegment
from envs.walks import walk_length


class SeedRange(StrictModel):
    """Seeds start, start + 1, ..., start + count - 1."""

    start: int = Field(0, ge=0)
    count: int = Field(10, ge=1, le=100_000)


class ScenarioGait(StrictModel):
    """The gait data a set walks: a dataset folder (None: the project configuration's) and
    the conditions of it to report one by one (None: the configuration's task)."""

    dataset: RelPath | None = None
    conditions: list[str] | None = Field(None, min_length=1)
    subjects: list[str] | None = Field(None, min_length=1)  # their conditions (None: every subject's)
    exclude_subjects: list[str] = []


class ScenarioSet(StrictModel):
    """One scenario set's YAML: its seeds, strides per seed, subject ranges and gait data."""

    name: str = ""
    description: str = ""
    seeds: SeedRange = SeedRange()
    strides: int = Field(3, ge=1, le=1000)
    randomisation: RandomisationConfig = RandomisationConfig()
    gait: ScenarioGait = ScenarioGait()
    condition: str | None = None  # set by `per_condition`: the one condition this set walks
    subject: str | None = None  # set by `split("subject")`: the one subject this set walks
    # a walk (envs/walks.py): the same segments for every seed, or a random walk per seed
    walk: list[WalkSegment] | None = Field(None, min_length=1)
    walk_chain: WalkChain | None = None

    @model_validator(mode="after")
    def _walk_sets_its_length(self) -> ScenarioSet:
        """A walk is as long as its strides: `strides` is then the walk's, not a setting."""
        if self.walk is not None and self.walk_chain is not None:
            raise ValueError("walk and walk_chain: give one (fixed segments, or a chain of random walks)")
        config = self.walk_config
        if config is None:
            return self
        if "strides" in self.model_fields_set and self.strides != walk_length(config):
            raise ValueError(
                f"strides={self.strides}: a walk's length is its own ({walk_length(config)} strides); "
                "remove strides (a walk_chain's length is walk_chain.strides)"
            )
        if self.gait.conditions:
            raise ValueError("gait.conditions: a walk draws its strides from its modes; remove them")
        self.__dict__["strides"] = walk_length(config)  # not self.strides =: that validates again
        return self

    @property
    def walk_config(self) -> WalkConfig | None:
        """The set's walk as the environment reads it (None: steady strides)."""
        if self.walk is None and self.walk_chain is None:
            return None
        return WalkConfig(segments=self.walk, chain=self.walk_chain)

    @model_validator(mode="after")
    def _conditions_are_drawn(self) -> ScenarioSet:
        """Walked as one set (training, evaluation), the conditions are drawn per episode."""
        if self.gait.conditions and self.randomisation.walking_speed_m_s is not None:
            raise ValueError(
                "gait.conditions walk at their own speeds; remove randomisation.walking_speed_m_s"
            )
        listed = self.gait.conditions or self.gait.subjects or self.gait.exclude_subjects
        if self.randomisation.body_mass_kg == "condition" and not (listed or self.randomisation.conditions):
            raise ValueError(
                "randomisation.body_mass_kg=condition: the drawn condition's mass; list gait.conditions "
                "or gait.subjects"
            )
        if self.gait.conditions and self.condition is None and not self.randomisation.conditions:
            self.randomisation = self.randomisation.model_copy(update={"conditions": self.gait.conditions})
        return self

    @property
    def seed_list(self) -> list[int]:
        """The set's seeds in order."""
        return list(range(self.seeds.start, self.seeds.start + self.seeds.count))

    def first_seeds(self, n: int) -> ScenarioSet:
        """The same set on only its first n seeds (all of them if it has fewer)."""
        seeds = self.seeds.model_copy(update={"count": min(n, self.seeds.count)})
        return self.model_copy(update={"seeds": seeds})

    def gait_config(self, gait: GaitConfig) -> GaitConfig:
        """The project's gait section under this set: its dataset and condition applied (a
        condition is walked at its own speed, so the walking speed is left to it)."""
        update: dict = {}
        if self.gait.dataset is not None:
            update["dataset"] = self.gait.dataset
        condition = self.condition or (self.gait.conditions or [None])[0]  # drawn ones: the first
        if condition is not None:
            update |= {"task": condition, "walking_speed_m_s": None}
        if not update:
            return gait
        try:
            return GaitConfig.model_validate({**gait.model_dump(), **update})
        except ValidationError as err:
            msg = err.errors()[0]["msg"].removeprefix("Value error, ")
            raise ConfigError(f"scenario set {self.name}: {msg} (list them in gait.conditions)") from None

    def split(self, by: str) -> list[ScenarioSet]:
        """One set per condition (`per_condition`) or per subject of the set's conditions (each
        drawing that subject's conditions per episode, named NAME:SUBJECT)."""
        if by == "condition":
            return self.per_condition()
        if by != "subject":
            raise ConfigError(f"--group-by {by!r}: allowed: condition, subject")
        from envs.gait_dataset import BOVI_DIR, read_meta

        meta = read_meta(self.gait.dataset or BOVI_DIR)
        conditions = self.gait.conditions or list(meta.conditions)
        nameless = [c for c in conditions if meta.conditions[c].subject is None]
        if nameless:
            raise ConfigError(
                f"scenario set {self.name}: --group-by subject: condition {nameless[0]!r} of gait dataset "
                f"{meta.name} names no subject (lab-file imports do: docs/lab-files.md)"
            )
        by_subject: dict[str, list[str]] = {}
        for c in conditions:
            by_subject.setdefault(str(meta.conditions[c].subject), []).append(c)
        return [
            self.model_copy(
                update={"name": f"{self.name}:{subject}", "subject": subject, **_drawing(self, members)}
            )
            for subject, members in by_subject.items()
        ]

    def per_condition(self) -> list[ScenarioSet]:
        """One set per listed condition (named NAME:CONDITION), or this set alone."""
        if not self.gait.conditions:
            return [self]
        own_mass = self.randomisation.body_mass_kg == "condition"  # drawn from [c]: c's subject's mass
        sets = []
        for c in self.gait.conditions:
            fixed = self.randomisation.model_copy(update={"conditions": [c] if own_mass else None})
            update = {"name": f"{self.name}:{c}", "condition": c, "randomisation": fixed}
            sets.append(self.model_copy(update=update))
        return sets


def scenario_names() -> list[str]:
    """Names of the shipped scenario sets."""
    return packaged_names("scenarios")


def load_scenario(name_or_path: str | Path) -> ScenarioSet:
    """A scenario set by name (shipped configs/scenarios/NAME.yaml) or by YAML path; its
    conditions are checked against its gait dataset."""
    path = Path(name_or_path)
    if path.suffix not in (".yaml", ".yml"):
        if str(name_or_path) not in scenario_names():
            raise ConfigError(
                f"unknown scenario set {str(name_or_path)!r}; valid: {', '.join(scenario_names())} "
                "(or a path to a YAML file)"
            )
        path = packaged(f"scenarios/{name_or_path}.yaml")
    scenario = load_model(path, None, ScenarioSet, option="scenario set")
    scenario.name = scenario.name or path.stem
    if scenario.gait.subjects or scenario.gait.exclude_subjects:
        scenario = _subjects_conditions(scenario, path)
    if scenario.gait.conditions:
        from envs.gait_dataset import BOVI_DIR, read_meta

        meta = read_meta(scenario.gait.dataset or BOVI_DIR)
        unknown = [c for c in scenario.gait.conditions if c not in meta.conditions]
        if unknown:
            raise ConfigError(
                f"{path}: gait.conditions {unknown} are not conditions of gait dataset {meta.name}; "
                f"valid: {', '.join(meta.conditions)}"
            )
    return scenario


def _subjects_conditions(scenario: ScenarioSet, path: Path) -> ScenarioSet:
    """The set with `gait.conditions` those of its subjects (drawn per episode)."""
    from envs.gait_dataset import BOVI_DIR, read_meta

    if scenario.gait.conditions:
        raise ConfigError(f"{path}: gait.conditions or gait.subjects / exclude_subjects, not both")
    meta = read_meta(scenario.gait.dataset or BOVI_DIR)
    known = {c.subject for c in meta.conditions.values() if c.subject is not None}
    unknown = [s for s in (scenario.gait.subjects or []) + scenario.gait.exclude_subjects if s not in known]
    if unknown:
        raise ConfigError(
            f"{path}: subjects {unknown} are not subjects of gait dataset {meta.name}; "
            f"valid: {', '.join(sorted(known)) or 'none (its conditions name no subject)'}"
        )
    wanted = set(scenario.gait.subjects or known) - set(scenario.gait.exclude_subjects)
    members = [c for c, m in meta.conditions.items() if m.subject in wanted]
    if not members:
        raise ConfigError(f"{path}: gait.exclude_subjects leaves no subject to walk")
    return scenario.model_copy(update=_drawing(scenario, members))


def _drawing(scenario: ScenarioSet, conditions: list[str]) -> dict:
    """The updates that make a set walk `conditions`, drawn per episode."""
    return {
        "gait": scenario.gait.model_copy(update={"conditions": conditions}),
        "randomisation": scenario.randomisation.model_copy(update={"conditions": conditions}),
    }
