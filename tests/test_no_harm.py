"""Earned authority (docs/no-harm.md) as the shipped walks method configures it."""

from __future__ import annotations

import pytest

from agents.train_config import load_train_config
from agents.training import project_config
from tests.conftest import ROOT


@pytest.mark.parametrize("path", sorted((ROOT / "configs" / "train").glob("*.yaml")), ids=lambda p: p.name)
def test_every_shipped_training_yaml_loads(path):
    cfg = project_config(load_train_config(path))
    assert cfg.env.action.mode in ("absolute", "residual")


def test_the_walks_method_trains_on_walks_with_earned_authority():
    train = load_train_config(ROOT / "configs" / "train" / "walks.yaml")
    cfg = project_config(train)
    assert train.training_scenario == "walks" and train.eval.scenario == "walks-validation"
    gate = cfg.env.action.authority
    assert gate is not None and (gate.from_error_deg, gate.full_error_deg) == (3.0, 4.0)
    headline = project_config(load_train_config(ROOT / "configs" / "train" / "headline.yaml"))
    assert cfg.env.observation == headline.env.observation  # the headline's observation, unchanged


def test_variants_can_be_chosen_on_another_labs_level_walking():
    """validation-camargo walks Camargo et al. 2021's level curves (not Bovi's), on seeds no
    reporting set uses."""
    from envs.gait_dataset import GAIT_DATA_DIR, read_meta
    from envs.scenario_sets import load_scenario

    chosen = load_scenario("validation-camargo")
    (level,) = chosen.per_condition()
    assert level.name == "validation-camargo:level"
    assert read_meta(chosen.gait.dataset).name == read_meta(GAIT_DATA_DIR / "camargo2021").name
    seeds = set(chosen.seed_list)
    for other in ("held-out", "randomised", "nominal", "validation", "walks-held-out"):
        assert not seeds & set(load_scenario(other).seed_list), other
