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
