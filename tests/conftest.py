"""Shared fixtures: the paper's configuration, loaded once."""

from __future__ import annotations

from pathlib import Path

import pytest

from agents.config import ProjectConfig, load_config

ROOT = Path(__file__).resolve().parents[1]
PAPER_YAML = ROOT / "configs" / "paper.yaml"


@pytest.fixture()
def paper_cfg() -> ProjectConfig:
    return load_config(PAPER_YAML)
